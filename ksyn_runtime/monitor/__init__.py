"""The live tree monitor: a browser page of a running cell (or a finished log), and the Foxglove live view.

    ksyn run tasks/mount_bulb.yaml --monitor 127.0.0.1:8080     # in-process, for this run
    ksyn monitor --connect tcp/127.0.0.1:7447 --http 127.0.0.1:8080
    ksyn monitor --log runs/<file>.mcap --http 127.0.0.1:8080   # with a time slider

`MonitorState` (state) turns bus values into the page's state, `Timeline` (logview) does it for a
log, `MonitorServer` and `BusFeed` (server) serve the page and feed it from the bus, subscribing
only. `live` attaches Foxglove's WebSocket server to the recorder's channels.
"""

from ksyn_runtime.monitor.logview import Timeline
from ksyn_runtime.monitor.server import BusFeed, MonitorServer, parse_address
from ksyn_runtime.monitor.state import MonitorState

__all__ = ["BusFeed", "MonitorServer", "MonitorState", "Timeline", "parse_address"]
