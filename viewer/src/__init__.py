"""Viewer: episodes, errors and severity in rerun (not built yet)."""
