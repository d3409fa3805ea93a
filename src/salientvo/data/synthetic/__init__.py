"""The synthetic world: textured 3D scenes rendered with exact depth and poses."""
