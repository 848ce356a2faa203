"""
Replaying a bag through the real nodes and recording what they publish (evaluate_tracks_dawn, render_tracks).

The nodes run as processes with their own parameter files (``cadenet_bringup.launcher``: graph.yaml), the bag
player at the bag's real rate; a recorder node of the caller's subscribes in this process, on the run's private
``ROS_DOMAIN_ID`` with localhost-only discovery.
"""
from __future__ import annotations

import os
import pathlib
import time
from typing import Callable


def replay(bag: pathlib.Path, nodes: list, overrides: list, domain_id: int, log_dir: pathlib.Path,
           make_recorder: Callable, progress: Callable[[], int], frames: int, rate: float = 1.0,
           duration: float = 0.0) -> tuple[object, int]:
    """
    Start ``nodes``, play ``bag`` (``duration`` s of it, 0 = all), record; return (recorder node, exit code).

    ``make_recorder()`` builds the recording rclpy node (called after rclpy is initialised on the domain);
    ``progress()`` says how many frames have come out, for the progress bar.
    """
    import rclpy
    from tqdm import tqdm

    from cadenet_bringup.demo import transport_overrides
    from cadenet_bringup.graph_spec import camera_subscribers, core_split, graph_nodes, player_node
    from cadenet_bringup.supervisor import Graph, run_graph
    from cadenet_bringup.probe import ProbeSpinner

    # a bag of compressed frames: every camera node reads <camera_topic>/compressed
    processes = graph_nodes(only=nodes, overrides=list(overrides) + transport_overrides(str(bag), overrides))
    cameras = camera_subscribers(n.executable for n in processes)
    processes.append(player_node(str(bag), rate, cameras,
                                 overrides=[f"duration:={duration}"] if duration else ()))
    core_split(processes)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    env.pop("ROS_LOCALHOST_ONLY", None)
    rclpy.init(domain_id=domain_id)
    recorder = make_recorder()
    spinner = ProbeSpinner(recorder)
    bar = tqdm(total=frames, desc="graph", unit="frame")

    def tick():
        done = min(frames, progress())
        if done != bar.n:
            bar.update(done - bar.n)

    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        code = run_graph(Graph(processes, env=env, prefix_output=False, log_dir=log_dir).start(), drain=5.0,
                         on_tick=tick)
    finally:
        bar.close()
        time.sleep(0.5)
        spinner.close()
        rclpy.try_shutdown()
    return recorder, code
