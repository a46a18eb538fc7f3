"""Applications built on the pipeline: the report, `reproduce`, online diagnosis and recovery."""
