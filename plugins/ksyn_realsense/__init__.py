"""ksyn_realsense plugin package."""
