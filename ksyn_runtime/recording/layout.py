"""The Foxglove layout of a cell: 3D (cloud, detections, hand), camera image, plots, log, tree.

`layout_for(cell)` builds it for any cell name; the package ships the sim cell's as
`ksyn_runtime/layouts/cell-sim.json` (import it in Foxglove: Layouts, Import from file).
`ksyn log layout --cell NAME --out FILE` writes the one for another cell.
"""

from __future__ import annotations

from importlib import resources
from typing import Any

COLORS = ("#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1")


def _plot(title: str, topic: str, field: str, labels: tuple[str, ...], extra: list[dict[str, Any]] | None = None
          ) -> dict[str, Any]:
    paths = [{"value": f"{topic}.{field}[{i}]", "enabled": True, "timestampMethod": "receiveTime", "label": name,
              "color": COLORS[i % len(COLORS)]} for i, name in enumerate(labels)]
    return {"title": title, "paths": paths + (extra or []), "showXAxisLabels": True, "showYAxisLabels": True,
            "showLegend": True, "legendDisplay": "floating", "isSynced": True, "xAxisVal": "timestamp",
            "sidebarDimension": 240}


def default_joints() -> tuple[str, ...]:
    """The joints of the default cell's hand spec (the plot labels of the shipped layout)."""
    from ksyn_runtime.cellconfig import load_cell
    from ksyn_runtime.hands.cell import cell_hand_name
    from ksyn_runtime.registry import default_registry

    registry = default_registry()
    return tuple(registry.hand_spec(cell_hand_name(load_cell(None), registry)).joint_names)


def layout_for(cell: str, joints: tuple[str, ...] | None = None) -> dict[str, Any]:
    """The layout JSON (Foxglove's `configById` / `layout` form) for cell `cell`.

    `joints` labels the joint, force and current plots (the hand spec's joint order); None = the
    default cell's hand's.
    """
    if joints is None:
        joints = default_joints()
    hand = f"/ksyn/{cell}/hand/state"
    config = {
        "3D!cell": {
            "followTf": "base", "followMode": "follow-pose",
            "scene": {"transforms": {"showLabel": False, "axisScale": 0.5}},
            "cameraState": {"perspective": True, "distance": 1.6, "phi": 55, "thetaOffset": 135,
                            "targetOffset": [0.4, 0, 0], "target": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
                            "fovy": 45, "near": 0.01, "far": 100},
            "topics": {f"/{cell}/cloud": {"visible": True, "pointSize": 3, "colorField": "rgba",
                                          "colorMode": "rgba"},
                       f"/{cell}/detections": {"visible": True}},
            "layers": {
                "grid": {"layerId": "foxglove.Grid", "instanceId": "grid", "label": "Table grid", "visible": True,
                         "frameLocked": True, "frameId": "base", "size": 2, "divisions": 20, "lineWidth": 1,
                         "color": "#248eff60", "position": [0, 0, 0], "rotation": [0, 0, 0], "order": 1},
                "hand": {"layerId": "foxglove.Urdf", "instanceId": "hand", "label": "Hand (URDF)", "visible": True,
                         "frameLocked": True, "sourceType": "topic", "topic": "/robot_description", "url": "",
                         "filePath": "", "parameter": "", "framePrefix": "hand/", "displayMode": "visual",
                         "fallbackColor": "#d0d0d0", "order": 2},
            },
        },
        "Image!camera": {"imageMode": {"imageTopic": f"/{cell}/camera/color",
                                       "calibrationTopic": f"/{cell}/camera/calibration"}},
        "Plot!joints": _plot("Hand joints (rad)", hand, "position_rad", joints),
        "Plot!forces": _plot("Finger forces (N)", hand, "force_n", joints, [
            {"value": f"{hand}.grip_force_n", "enabled": True, "timestampMethod": "receiveTime",
             "label": "grip force", "color": "#000000"}]),
        "Plot!currents": _plot("Motor currents (A)", hand, "current_a", joints),
        "Log!events": {"searchTerms": [], "minLogLevel": 1, "topicToRender": f"/ksyn/{cell}/log"},
        "RawMessages!tree": {"topicPath": f"/ksyn/{cell}/tree", "diffEnabled": False, "diffMethod": "custom",
                             "diffTopicPath": "", "showFullMessageForDiff": False, "expansion": "all"},
    }
    layout = {
        "direction": "row", "splitPercentage": 55,
        "first": {"direction": "column", "splitPercentage": 70, "first": "3D!cell", "second": "Image!camera"},
        "second": {"direction": "column", "splitPercentage": 62,
                   "first": {"direction": "column", "first": "Plot!joints",
                             "second": {"direction": "column", "first": "Plot!forces", "second": "Plot!currents"}},
                   "second": {"direction": "row", "first": "Log!events", "second": "RawMessages!tree"}},
    }
    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": layout}


def topics_of(layout: dict[str, Any]) -> set[str]:
    """Every topic a layout shows (for tests: each must exist in a run's log)."""
    out: set[str] = set()
    for panel in layout["configById"].values():
        out.update(panel.get("topics", {}))
        for layer in panel.get("layers", {}).values():
            if layer.get("sourceType") == "topic":
                out.add(layer["topic"])
        for p in panel.get("paths", []):
            out.add(p["value"].split(".", 1)[0])
        mode = panel.get("imageMode", {})
        out.update(v for k, v in mode.items() if k.endswith("Topic") and v)
        for k in ("topicToRender", "topicPath"):
            if k in panel:
                out.add(panel[k])
    return out


def shipped_layout_text() -> str:
    """The sim cell's layout file shipped in the package."""
    return resources.files("ksyn_runtime").joinpath("layouts", "cell-sim.json").read_text()
