"""The online odometry: patch graph, keyframes, motion model, bundle adjustment."""
