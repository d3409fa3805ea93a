"""Neural network parts: encoders, salient patch selection, correlation, update operator."""
