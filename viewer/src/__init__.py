"""Viewer: recordings, dataset splits and evaluation reports in rerun (`punctures view`)."""
