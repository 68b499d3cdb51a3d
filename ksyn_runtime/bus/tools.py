"""One-shot bus actions of the command line (`ksyn hand clear-error --connect EP`)."""

from __future__ import annotations

from typing import Any

from ksyn_runtime.bus.clients import HandClient
from ksyn_runtime.bus.security import cell_security
from ksyn_runtime.bus.session import acquire_session, release_session
from ksyn_runtime.errors import BusError


def clear_hand_error(cell: Any, connect: str, role: str = "operator", timeout_s: float = 5.0) -> str:
    """Ask the hand served for `cell` at `connect` to clear its driver fault; returns what it still reports.

    With the cell's security the certificate of `role` is used (`operator` or `runner` may).
    """
    session = acquire_session(cell.zenoh, connect=connect, security=cell_security(cell, role))
    hand = HandClient(session, cell.name, timeout_s)
    try:
        reply = hand.clear_error(timeout_s).result()
    except BusError as exc:
        raise BusError(f"hand clear-error over {connect}: {exc}") from None
    finally:
        hand.close()
        release_session()
    return str(reply.get("fault", ""))
