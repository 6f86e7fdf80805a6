"""Writes foxglove/multilift.json: the Foxglove layout for a flight log or the live view.

Built with the foxglove-sdk's layout classes (`foxglove.layouts`): the 3D panel (display
and fixed frame `enu`, z up, so PX4's NED flight shows the right way up; the scene on),
commanded tension and battery power per vehicle, the mission state and the event log.
tests/test_flightlog_flight.py checks that the file in the repository is what this script
writes and that every topic and field it names is in a mock flight's log.

    .venv/bin/python scripts/foxglove_layout.py [OUT]   (default foxglove/multilift.json)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from groundstation.flightlog import scene as sc
from groundstation.flightlog import schemas as s

N_VEHICLES = 4
OUT = Path(__file__).resolve().parents[1] / "foxglove" / "multilift.json"


def _three_d() -> fl.ThreeDeePanel:
    scene = fl.BaseRendererSceneUpdateTopicSettings(visible=True)
    topics = {sc.SCENE_TOPIC: scene, sc.STATIC_TOPIC: scene}
    grid = fl.BaseRendererGridLayerSettings(
        visible=True,
        frame_id=sc.ENU_FRAME,
        size=10,
        divisions=10,
        label="Grid",
        order=1,
        instance_id="grid",
        layer_id="foxglove.Grid",
    )
    return fl.ThreeDeePanel(
        title="multilift (ENU view of PX4's NED)",
        config=fl.ThreeDeeConfig(
            follow_tf=sc.ENU_FRAME,
            fixed_frame=sc.ENU_FRAME,
            camera_state=fl.ThreeDeeCameraState(distance=9.0, perspective=True, phi=60.0),
            topics=topics,
            layers={"grid": grid},
        ),
    )


def _plot(title: str, series: list[tuple[str, str]], y_label_unit: str) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=f"{title} ({y_label_unit})",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=path, label=label, enabled=True, timestamp_method="receiveTime")
                for label, path in series
            ],
            show_legend=True,
            x_axis_val="timestamp",
        ),
    )


def layout() -> fl.Layout:
    """The whole layout."""
    tension = [(f"T{k}", f"{s.CABLE_COMMAND_TOPIC}.tensions_n[{k}]") for k in range(N_VEHICLES)]
    power = [(f"P{k}", f"{s.BATTERY_TOPIC.format(slot=k)}.power_w") for k in range(N_VEHICLES)]
    state = fl.StateTransitionsPanel(
        title="mission state",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(
                    value=f"{s.TRANSITION_TOPIC}.to_state", timestamp_method="receiveTime"
                )
            ]
        ),
    )
    events = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render=s.LOG_TOPIC))
    plots = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(content=_plot("commanded cable tension", tension, "N")),
            fl.SplitItem(content=_plot("battery power", power, "W")),
            fl.SplitItem(proportion=0.5, content=state),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(
                    proportion=3,
                    content=fl.SplitContainer(
                        direction="column",
                        items=[
                            fl.SplitItem(proportion=3, content=_three_d()),
                            fl.SplitItem(proportion=1, content=events),
                        ],
                    ),
                ),
                fl.SplitItem(proportion=2, content=plots),
            ],
        )
    )


def layout_json() -> str:
    """The file's text: the SDK's JSON, indented."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else OUT
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(layout_json())
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
