"""`python -m ksyn_runtime` is `ksyn`."""

import sys

from ksyn_runtime.cli import main

sys.exit(main())
