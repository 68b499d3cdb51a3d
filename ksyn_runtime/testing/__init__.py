"""Test doubles shared by the test suite, `ksyn bench tree` and plugin authors' own tests.

- `ManualClock` (from `ksyn_runtime.clock`): time moves only when slept on.
- `FakeCell` and friends (`ksyn_runtime.testing.fake_cell`): a cell with instant, scriptable
  clients and no bus, for skill, runner and tree tests.
"""

from ksyn_runtime.clock import ManualClock
from ksyn_runtime.testing.fake_cell import E_FAKE, FakeCell, FakePending, fake_detection

__all__ = ["E_FAKE", "FakeCell", "FakePending", "ManualClock", "fake_detection"]
