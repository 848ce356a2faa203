"""
cadenet_launch: start the CADENet graph as separate processes (no ``ros2 launch`` needed).

    cadenet_launch                                  # safety, tracker, quality, experience
    cadenet_launch --bag data/dawn_bag --rate 1.0   # ... and replay a bag; stop when it is done
    cadenet_launch --without experience_node -p safety_node:publish_debug_image:=true
    cadenet_launch --namespace /front --bag front_bag       # a second camera's graph, beside the first
    cadenet_launch --bag data/dawn_bag --with overlay_node,foxglove_bridge   # ... and the live views
    cadenet_launch --preset tracker_node=paper --params-file tracker_node=mine.yaml   # layered parameter files

The nodes, their packages and parameter files come from cadenet_bringup/config/graph.yaml, the
same file launch/cadenet.launch.py reads. Parameter files are layered, later ones winning: the node's own
(graph.yaml's), then each ``--preset NODE=NAME`` (the node package's ``config/presets/NAME.yaml``), then each
``--params-file NODE=FILE``, then each ``-p``. Each node's output is prefixed with its name. Ctrl-C
(SIGINT) or SIGTERM is forwarded to every node, and the launcher exits 0 once they have stopped.

Scheduling: a node with ``realtime_priority`` in graph.yaml (the safety node and the tracker: the path to
/cadenet/tracks) starts under SCHED_RR at that priority where the launcher may grant it (root, CAP_SYS_NICE or
RLIMIT_RTPRIO; see cadenet_common.scheduling), so programs outside the graph cannot take its CPU; where it may
not, the launcher says so once and the node runs under the normal scheduler (``--no-realtime`` asks for that).
Round-robin and not FIFO: a DDS thread that busy-waits for another thread of its node must not keep that thread off
the core (cadenet_common.scheduling).

Managed nodes (graph.yaml ``managed: true``: the safety, quality and experience nodes, lifecycle nodes) start with
``autostart:=false``; the launcher configures and activates each (cadenet_bringup.lifecycle_driver), prints each
state it reaches, and treats a refused configure as a configuration error (``--no-lifecycle``: they bring
themselves up).

Supervision, as ROS 2 launch's ``respawn``: a node that dies is reported (its exit status, or the signal that killed
it) and, where graph.yaml says ``respawn: true``, started again with a back-off; the background streams come back one
at a time while the safety stream and the tracker keep running. Losing a ``required`` node (the safety node, the
tracker) stops the graph with its status; when the bag player finishes, the graph drains for ``--drain`` s and
stops (cadenet_bringup.supervisor has the details; cadenet_bringup.graph_spec reads graph.yaml).
"""
from __future__ import annotations

import argparse
import pathlib
import sys

from cadenet_bringup.graph_spec import (camera_subscribers, core_split, graph_nodes, internal_edges, node_items,
                                        normalise_namespace, PLAYER, player_node)
from cadenet_bringup.supervisor import Graph, run_graph


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cadenet_launch", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graph", type=pathlib.Path, help="graph YAML (default: cadenet_bringup's)")
    parser.add_argument("--only", default="", help="comma-separated node names to start")
    parser.add_argument("--without", default="", help="comma-separated node names to leave out")
    parser.add_argument("--with", dest="enable", default="",
                        help="comma-separated optional nodes to start too (overlay_node, foxglove_bridge)")
    parser.add_argument("--bag", help="also replay this rosbag2; stop when it is done")
    parser.add_argument("--rate", type=float, default=1.0, help="bag playback speed factor")
    parser.add_argument("--drain", type=float, default=3.0, help="s to let nodes finish after the bag")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="parameter override for one node, e.g. safety_node:confidence:=0.3")
    parser.add_argument("--preset", action="append", default=[], metavar="NODE=NAME",
                        help="layer the node's preset NAME over its parameter file, e.g. tracker_node=paper "
                             "(its package's config/presets/NAME.yaml)")
    parser.add_argument("--params-file", action="append", default=[], metavar="NODE=FILE",
                        help="layer FILE over the node's parameter file and presets (its values win)")
    parser.add_argument("--namespace", default="", help="run every node (and the bag player) in this namespace, "
                        "e.g. /front: topics resolve to /front/camera/image_raw, /front/cadenet/tracks, ...")
    parser.add_argument("--log-dir", type=pathlib.Path, help="also write each node's output to DIR/<node>.log")
    parser.add_argument("--no-respawn", action="store_true",
                        help="never restart a node that dies (graph.yaml 'respawn'); a required one stops the graph")
    parser.add_argument("--no-realtime", action="store_true",
                        help="run every node under the normal scheduler (graph.yaml 'realtime_priority' ignored)")
    parser.add_argument("--no-lifecycle", action="store_true",
                        help="let the managed nodes bring themselves up (autostart) instead of configuring and "
                             "activating them through their lifecycle services")
    parser.add_argument("--no-core-split", action="store_true",
                        help="do not give the safety stream cores of its own (see graph.yaml 'priority')")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    split = lambda text: [t for t in text.split(",") if t]  # noqa: E731
    try:
        namespace = normalise_namespace(args.namespace)
        nodes = graph_nodes(args.graph, split(args.only), split(args.without), args.param,
                            node_items(args.params_file, "--params-file"), namespace,
                            realtime=not args.no_realtime, enable=split(args.enable),
                            presets=node_items(args.preset, "--preset"))
        if args.bag:
            cameras = camera_subscribers(n.executable for n in nodes)
            player_overrides = [o.split(":", 1)[1] for o in args.param if o.split(":", 1)[0] == PLAYER]
            nodes.append(player_node(args.bag, args.rate, cameras, player_overrides, namespace,
                                     internal_edges(n.executable for n in nodes)))
            if args.no_realtime:
                nodes[-1].realtime_priority = 0
        for node in nodes:
            node.command()  # fail early, with the reason, if an executable is missing
    except (FileNotFoundError, ValueError, KeyError) as error:
        print(f"cadenet_launch: {error}", file=sys.stderr)
        return 2
    if not args.no_core_split:
        core_split(nodes)
    print("[cadenet_launch] starting " + ", ".join(n.label + (f" (cpus {n.cpus})" if n.cpus else "") for n in nodes),
          flush=True)
    graph = Graph(nodes, log_dir=args.log_dir, drive_lifecycle=not args.no_lifecycle).start()
    return run_graph(graph, drain=args.drain, respawn=not args.no_respawn)


if __name__ == "__main__":
    sys.exit(main())
