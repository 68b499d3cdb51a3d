"""ksyn_baselines plugin package."""
