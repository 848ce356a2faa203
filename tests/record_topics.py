"""
Record what the CADENet graph publishes, from another host: a test helper run as its own process.

    python tests/record_topics.py OUT.json DOMAIN_ID SECONDS

Subscribes the safety detections, the fused quality detections and the tracks (the topics of the root
namespace), and writes every message's stamp, arrival time and counts to OUT.json when SECONDS have passed or
on SIGINT/SIGTERM; meanwhile OUT.json.progress holds the counts so far, once a second, so that a test can wait
for what it needs instead of sleeping for a time the machine's speed decides. System tests run it inside a
network namespace of their own.
"""
import json
import pathlib
import signal
import sys
import threading
import time

from cadenet_msgs.msg import DetectionArray, TrackArray

from cadenet_common.ros.conversions import stamp_to_nanoseconds
from cadenet_common.ros.qos import BEST_EFFORT_QOS, RELIABLE_QOS
from cadenet_testing import RosListener

TOPICS = (("/cadenet/safety/detections", DetectionArray, RELIABLE_QOS),
          ("/cadenet/quality/detections", DetectionArray, BEST_EFFORT_QOS),
          ("/cadenet/tracks", TrackArray, RELIABLE_QOS))


def summary(listener: RosListener) -> dict:
    out = {}
    for topic, _, _ in TOPICS:
        with listener.lock:
            messages, arrivals = list(listener.messages.get(topic, [])), list(listener.arrival.get(topic, []))
        out[topic] = [{"stamp_ns": stamp_to_nanoseconds(m.header.stamp), "arrival": a,
                       "late_fused": int(getattr(m, "late_detections_fused", 0))} for m, a in zip(messages, arrivals)]
    return out


def main() -> int:
    output, domain, seconds = pathlib.Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    listener = RosListener(domain, "record_topics", localhost_only=False)
    for topic, kind, qos in TOPICS:
        listener.subscribe(kind, topic, qos)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    progress = output.with_name(output.name + ".progress")
    deadline = time.monotonic() + seconds
    while not stop.wait(min(1.0, max(0.0, deadline - time.monotonic()))) and time.monotonic() < deadline:
        record = summary(listener)
        progress.write_text(json.dumps({topic: len(messages) for topic, messages in record.items()}
                                       | {"late_fused_max": max([t["late_fused"] for t in record["/cadenet/tracks"]],
                                                                default=0)}))
    output.write_text(json.dumps(summary(listener)))
    listener.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
