"""Data: dataset readers and the synthetic world (rendered sequences, homography sequences)."""
