"""ksyn_sim plugin package."""
