"""Run logs: one MCAP file per run with every bus sample, Foxglove views, attachments and outcome.

``Recorder`` writes (``open_cell(..., log_path=...)`` starts one); ``summarize``, ``iter_messages``
and ``iter_samples`` read, also files cut short by a crash.
"""

from ksyn_runtime.recording.reader import (
    KsynDecoderFactory,
    Message,
    iter_messages,
    iter_samples,
    read_metadata,
    summarize,
)
from ksyn_runtime.recording.writer import RAW_ENCODING, Recorder

__all__ = ["RAW_ENCODING", "KsynDecoderFactory", "Message", "Recorder", "iter_messages", "iter_samples", "read_metadata", "summarize"]
