import sys

from oc_jax.cli import main

sys.exit(main())
