"""Settings for reproducible arithmetic, shared by the training loop and the command-line
tools (a lower layer than both, so that neither imports the other for them)."""

#: cuBLAS needs a fixed workspace for deterministic results on CUDA
#: (the value of ``CUBLAS_WORKSPACE_CONFIG``)
CUBLAS_WORKSPACE = ":4096:8"
