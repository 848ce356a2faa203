"""set_niceness renices every thread of the process, those already running too (Linux keeps a nice per thread)."""
import os
import subprocess
import sys

SCRIPT = """
import os, threading, time
from cadenet_common.scheduling import set_niceness
started = threading.Event()
release = threading.Event()
seen = {}
def worker():
    started.set()
    release.wait()
    seen["worker"] = os.getpriority(os.PRIO_PROCESS, 0)
thread = threading.Thread(target=worker)
thread.start()
started.wait()
now = set_niceness(7)
late = threading.Thread(target=lambda: seen.setdefault("later", os.getpriority(os.PRIO_PROCESS, 0)))
late.start(); late.join()
release.set(); thread.join()
assert set_niceness(3) == 7  # never lowered
print(now, seen["worker"], seen["later"], os.getpriority(os.PRIO_PROCESS, 0))
"""


def test_every_thread_is_reniced_and_the_niceness_never_goes_down():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60,
                         env=os.environ)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["7", "7", "7", "7"], out.stdout
