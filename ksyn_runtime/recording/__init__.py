"""Run logs: one MCAP file per run, written with foxglove-sdk; every channel has a schema.

`Recorder` writes (`open_cell(..., log_path=...)` starts one); `summarize`, `iter_bus`,
`iter_decoded`, `iter_messages` and `iter_samples` read, also files cut short by a crash.
"""

from ksyn_runtime.recording.channels import LogChannels
from ksyn_runtime.recording.reader import (
    BusSample,
    KsynDecoderFactory,
    Message,
    iter_bus,
    iter_decoded,
    iter_messages,
    iter_samples,
    read_metadata,
    summarize,
)
from ksyn_runtime.recording.writer import RAW_ENCODING, Recorder

__all__ = ["RAW_ENCODING", "BusSample", "KsynDecoderFactory", "LogChannels", "Message", "Recorder", "iter_bus",
           "iter_decoded", "iter_messages", "iter_samples", "read_metadata", "summarize"]
