"""ksyn_inspire plugin package."""
