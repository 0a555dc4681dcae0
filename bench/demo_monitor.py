"""The bringup demo's monitor as a process of its own, for bench/dashboard_cost.py."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from jointctl_ros.apps.demo import Demo

READY = "demo monitor running"


def main(argv: list[str] | None = None) -> int:
    """Run the monitor from the command line:

        python -m bench.demo_monitor [--time-step 0.001] [--goals]

    Runs :class:`jointctl_ros.apps.demo.Demo` (it reads every ``~/controller_state``
    with the lean reader and prints a summary line a second; with ``--goals`` it also sends
    the demo's motion) in the domain of ``ROS_DOMAIN_ID`` until SIGINT or SIGTERM, as
    ``bringup --demo`` runs it.
    """
    parser = argparse.ArgumentParser(prog="python -m bench.demo_monitor", description=__doc__)
    parser.add_argument("--time-step", type=float, default=0.001, help="the bridge's [s]")
    parser.add_argument("--goals", action="store_true", help="send the demo's motion too")
    args = parser.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    demo = Demo(int(os.environ.get("ROS_DOMAIN_ID", "0")), args.time_step, args.goals)
    print(READY, flush=True)
    try:
        stop.wait()
    finally:
        demo.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
