"""Make docs/dashboard.png: the real dashboard process, fed real monitor statuses over DDS,
rendered by headless Chromium.

The statuses come from the monitor's own session logic (`SessionMonitor`, the same code the
node runs) replaying the bundled Lift demonstrations as three live sessions for ten minutes of
stream time: "arm" with the commands leading by 2 frames, "left_arm" aligned, and "right_arm"
whose logging changes from 0 to 3 frames late in the run. They are published in a few
seconds with stamps spread over those ten minutes, so the plots show the history.

    .venv/bin/python scripts/dashboard_screenshot.py [-o docs/dashboard.png]
"""
from __future__ import annotations

import argparse
import os
import random
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MINUTES = 10.0


def _runs() -> list[tuple[float, list]]:
    """[(stream time, [SessionResult per session])] every audit period."""
    from actsync_ros.eval.monitor_replay import load_episodes, monitor_params, teleop_stream
    from actsync_ros.monitor.config import parse_parameters
    from actsync_ros.monitor.session import SessionMonitor

    eps = load_episodes(ROOT / "actsync_ros" / "data" / "lift_sample.hdf5")
    rng = np.random.default_rng(7)
    n = int(MINUTES * 60 / 4.0) + 1                       # episodes last ~3 s + 1 s pause
    order = [int(i) for i in rng.integers(0, len(eps), n)]
    change_at = MINUTES * 60 - 150.0
    leads = {"arm": lambda t: 2, "left_arm": lambda t: 0,
             "right_arm": lambda t: 0 if t < change_at else 3}
    names = list(leads)
    params = monitor_params(sessions=names)
    for name in names:
        params.update({f"{name}.{k.split('.', 1)[1]}": v for k, v in params.items()
                       if k.startswith("arm.")})
    cfg = parse_parameters(params)
    mons = {s.name: SessionMonitor(s, cfg) for s in cfg.sessions}
    streams = {name: teleop_stream(eps, order, leads[name])[0] for name in names}
    end = min(s[-1][0] for s in streams.values())
    pos = dict.fromkeys(names, 0)
    out = []
    t = cfg.audit_period_s
    while t <= end:
        for name in names:
            events = streams[name]
            while pos[name] < len(events) and events[pos[name]][0] < t:
                stamp, role, value = events[pos[name]]
                mons[name].ingest(role, stamp, np.asarray(value, dtype=float), stamp, stamp)
                pos[name] += 1
        out.append((t, [mons[name].evaluate(t, t) for name in names]))
        t += cfg.audit_period_s
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "dashboard.png")
    args = p.parse_args()
    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(120, 200))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    from test.browser import start_browser
    from test.ros.dashboard_proc import Dashboard, StatusPublisher

    runs = _runs()
    print(f"{len(runs)} audits per session replayed", file=sys.stderr)
    pub = StatusPublisher(depth=1000)
    dash = Dashboard()
    try:
        url = dash.wait_url()
        pub.wait_for_subscriber()
        t_end = runs[-1][0]
        now = time.time()
        for t, results in runs:
            pub.publish(results, now - (t_end - t))
            time.sleep(0.005)
        with start_browser(width=1360, height=900) as b:
            b.navigate(url)
            b.wait_for("document.querySelectorAll('.card path.latency-line').length === 3")
            last, stable = -1, 0
            while stable < 3:                    # until the last statuses are in
                time.sleep(0.3)
                n = sum(len(s["history"]) for s in dash.status()["sessions"].values())
                stable = stable + 1 if n == last else 0
                last = n
            time.sleep(1.2)                      # one more poll of the page
            args.output.parent.mkdir(parents=True, exist_ok=True)
            b.screenshot(args.output)
        print(f"wrote {args.output}: {last} statuses of {3 * len(runs)} received",
              file=sys.stderr)
    finally:
        dash.stop()
        pub.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
