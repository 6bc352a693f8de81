import oc_jax  # noqa: F401  (sets the XLA:CPU flag before jax initialises its backend)
