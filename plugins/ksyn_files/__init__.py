"""ksyn_files plugin package."""
