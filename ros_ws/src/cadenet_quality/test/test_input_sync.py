"""The quality stream's pairing of a frame with its safety detections (cadenet_quality.input_sync), ROS-free."""
import threading
import time

from cadenet_quality.input_sync import SafetyByStamp


def test_a_frame_takes_its_own_safety_array_once_and_the_oldest_fall_out():
    arrays = SafetyByStamp(size=2)
    for stamp in (10, 20, 30):
        arrays.put(stamp, f"array {stamp}")
    assert len(arrays) == 2
    now = time.perf_counter()
    assert arrays.take(30, now) == "array 30" and arrays.take(30, now) is None, "taken once"
    assert arrays.take(10, now) is None, "beyond size: the oldest went"
    assert arrays.missing == 2 and arrays.take(20, now) == "array 20"


def test_the_worker_waits_for_an_array_in_flight_until_its_deadline_only():
    arrays = SafetyByStamp()
    threading.Timer(0.05, arrays.put, args=(7, "late array")).start()
    start = time.perf_counter()
    assert arrays.take(7, start + 5.0) == "late array"
    assert time.perf_counter() - start < 4.0, "woken when it came, not at the deadline"
    start = time.perf_counter()
    assert arrays.take(8, start + 0.1) is None and arrays.missing == 1
    assert time.perf_counter() - start >= 0.09, "waited until the deadline"
    assert arrays.take(9, start - 1.0) is None, "a past deadline does not wait"
