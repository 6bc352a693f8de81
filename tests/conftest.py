import jax

from oc_jax.quiet import configure_runtime

configure_runtime()  # the CLI's XLA:CPU flag, before jax initialises its backend

# Equivalence tests compare programs whose matmuls differ in shape; on GPUs the default float32
# matmul precision (TF32) alone differs by ~1e-3, so tests run at full precision everywhere.
jax.config.update("jax_default_matmul_precision", "highest")
