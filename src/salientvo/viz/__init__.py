"""Pictures and exports: trajectory plots, point clouds."""
