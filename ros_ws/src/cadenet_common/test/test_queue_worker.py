"""QueueWorker: every item in order on its own thread, bounded, and a stop that does not wait for a stuck item."""
import threading
import time

from cadenet_common.ros.node_tools import QueueWorker


def wait_until(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.005)
    return predicate()


def test_every_item_is_processed_in_order_off_the_callers_thread():
    seen, threads = [], set()

    def process(item):
        seen.append(item)
        threads.add(threading.current_thread().name)

    worker = QueueWorker(process, "queue_test", on_error=lambda text: None)
    for i in range(50):
        assert worker.offer(i)
    assert wait_until(lambda: worker.processed == 50)
    assert seen == list(range(50)) and threads == {"queue_test"} and worker.dropped == 0
    assert worker.idle and worker.stop()


def test_beyond_capacity_an_item_is_dropped_and_counted_and_failures_are_reported():
    release, errors = threading.Event(), []

    def process(item):
        release.wait()
        if item == "bad":
            raise ValueError("bad item")

    worker = QueueWorker(process, "queue_test", on_error=errors.append, capacity=2)
    assert worker.offer("held")  # taken at once, then blocked in process
    assert wait_until(lambda: not worker.idle and worker.offered == 1)
    time.sleep(0.05)
    assert worker.offer("bad") and worker.offer("ok")
    assert not worker.offer("one too many") and worker.dropped == 1
    release.set()
    assert wait_until(lambda: worker.processed + worker.failed == 3)
    assert worker.failed == 1 and "bad item" in errors[0]
    assert worker.stop()


def test_stop_returns_within_its_grace_while_an_item_is_stuck_and_the_rest_are_left():
    started, stuck, done = threading.Event(), threading.Event(), []

    def process(item):
        if item == 0:
            started.set()
            stuck.wait()
        else:
            done.append(item)

    worker = QueueWorker(process, "queue_test", on_error=lambda text: None)
    for i in range(3):
        worker.offer(i)
    assert started.wait(5.0)
    started = time.monotonic()
    assert worker.stop(timeout=0.3) is False  # still inside item 0
    assert time.monotonic() - started < 2.0
    stuck.set()
    assert wait_until(lambda: not worker._thread.is_alive(), 5.0) and done == []  # 1 and 2 were left, not run
