"""ksyn: vision-based adaptation to kernelized synergies, as a robot-cell runtime.

The core (this package) holds the pure math (`ksyn_runtime.synergy`), the perception pipeline
(`ksyn_runtime.perception`), the task-tree machinery, the bus and the recorder. Hardware and
simulation backends are pluggy plugins discovered from the entry-point group `ksyn`.
"""

import pluggy

__version__ = "0.1.0"

#: Decorator for plugin hook implementations (re-exported like datasette does).
hookimpl = pluggy.HookimplMarker("ksyn")

__all__ = ["__version__", "hookimpl"]
