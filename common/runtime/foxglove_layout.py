"""The Foxglove layout shipped in docs/foxglove-layout.json, built with foxglove-sdk's layout
types so that it names exactly the topics the recorder writes (common.runtime.mcap_trace).

    python -m common.runtime.foxglove_layout > docs/foxglove-layout.json

Panels: the 3D view (both arms from their URDF topics and /tf, the obstacles on /scene),
joint positions of master and slave, the errors against their thresholds, and the torques.
tests/test_recording.py holds the shipped file equal to this module's output.
"""

from __future__ import annotations

import sys

from .mcap_trace import SCENE_TOPIC

JOINTS = (0, 1, 2)
NAMES = ("waist", "shoulder", "elbow")


def build_layout():
    import foxglove.layouts as fl

    def plot(title: str, series: list[tuple[str, str]]):
        return fl.PlotPanel(config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=path, label=label, timestamp_method="receiveTime") for path, label in series]),
            title=title)

    positions = plot("joint positions (rad)", [(f"/{r}/joint_states.position[{j}]", f"{r} {NAMES[j]}")
                                               for r in ("master", "slave") for j in JOINTS])
    errors = plot("master errors e_m and thresholds (rad)",
                  [(f"/master/status.error[{j}]", f"e_m {NAMES[j]}") for j in JOINTS]
                  + [(f"/master/status.threshold[{j}]", f"epsilon {NAMES[j]}") for j in JOINTS])
    torques = plot("torques (N*m): master tau_h, slave tau_s",
                   [(f"/{r}/joint_states.effort[{j}]", f"{r} {NAMES[j]}") for r in ("master", "slave") for j in JOINTS])
    three_d = fl.ThreeDeePanel(title="both arms and the obstacles", config=fl.ThreeDeeConfig(
        follow_tf="world",
        topics={SCENE_TOPIC: fl.BaseRendererRosMarkerTopicSettings(visible=True)},
        layers={f"urdf-{r}": fl.BaseRendererUrdfLayerSettings(layer_id="foxglove.Urdf", label=f"{r} (URDF)",
                                                              source_type="topic", topic=f"/{r}/robot_description")
                for r in ("master", "slave")}))
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=three_d),
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=positions), fl.SplitItem(content=errors), fl.SplitItem(content=torques)])),
    ]))


def layout_json() -> str:
    import json
    return json.dumps(json.loads(build_layout().to_json()), indent=2, sort_keys=True) + "\n"


if __name__ == "__main__":  # pragma: no cover
    sys.stdout.write(layout_json())
