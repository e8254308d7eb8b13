"""The robot's own geometry: its collision meshes, collision and the work cell (used by plan,
simulate and the report's 3-D view)."""
