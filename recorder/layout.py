"""The Foxglove layout that ships with the repo (docs/foxglove-layout.json).

Built with the ``foxglove-sdk`` layout API rather than written by hand, so the topics it
names are the ones the recorder and the live view publish (recorder/scene.py): a 3-D panel
looking down on the arena with every scene topic on, and plots of the world's telemetry
(order, degree, real-time factor, radio lag). ``python -m recorder layout -o FILE`` writes
it; a test checks the shipped file is what this builds.
"""

from __future__ import annotations

import json

from recorder import scene as scene_mod

TELEMETRY = "/world/telemetry"


def build() -> dict:
    """The layout as a JSON-ready dict."""
    from foxglove import layouts as L
    topics = {tp: L.BaseRendererSceneUpdateTopicSettings(visible=True) for tp in scene_mod.TOPICS}
    top_down = L.ThreeDeeCameraState(distance=60.0, perspective=False, phi=0.0,
                                     target=(20.0, 20.0, 0.0), theta_offset=0.0)
    three_d = L.ThreeDeePanel(title="arena", config=L.ThreeDeeConfig(
        topics=topics, camera_state=top_down, follow_tf=scene_mod.FRAME,
        fixed_frame=scene_mod.FRAME))

    def plot(title: str, *series: tuple[str, str]):
        return L.PlotPanel(title=title, config=L.PlotConfig(paths=[
            L.PlotSeries(value=f"{TELEMETRY}.{path}", label=label, enabled=True,
                         timestamp_method="receiveTime") for path, label in series],
            show_legend=True))

    plots = L.SplitContainer(direction="column", items=[
        L.SplitItem(content=plot("consensus", ("order", "order"), ("degree", "mean degree"))),
        L.SplitItem(content=plot("radio lag (ms)", ("ext.radio_lag_ms.p50", "p50"),
                                 ("ext.radio_lag_ms.p99", "p99"))),
        L.SplitItem(content=plot("real time", ("rtf", "real-time factor"),
                                 ("alive", "agents alive"))),
    ])
    layout = L.Layout(content=L.SplitContainer(direction="row", items=[
        L.SplitItem(proportion=2.0, content=three_d), L.SplitItem(proportion=1.0, content=plots)]))
    return json.loads(layout.to_json())


def write(path: str) -> None:
    with open(path, "w") as f:
        json.dump(build(), f, indent=1, sort_keys=True)
        f.write("\n")
