"""The live viewer's memory: RSS of the served Rerun viewer over a `softarm train --view serve`.

    softarm bench view-memory --steps 3000 [--every 5] [--set k=v ...]

Runs the installed ``softarm train`` as a child process (the same code path a user
runs), finds the ``rerun --serve-web`` process it starts, and samples that process's
resident set size (``/proc/PID/status`` VmRSS) every ``every`` seconds until the run
ends. Prints the configured budget (``viz.view.frame_budget_bytes``), the allowed
ceiling (budget + 25 %), the peak and the last samples, MiB. A benchmark, not a test:
it prints numbers and asserts nothing. Linux only (reads /proc). Blocks for the run
(about 4-8 min for 3000 steps on a 2-core machine).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from softarm_cli.config import Config
from softarm_cli.viz.view import frame_budget_bytes

MIB = 2**20


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(x) for x in f.read().split()]
    except OSError:
        pass
    return out


def _rss_bytes(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _is_rerun(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            argv = f.read().split(b"\0")
    except OSError:
        return False
    return bool(argv) and Path(argv[0].decode(errors="replace")).name.startswith("rerun") \
        and b"--serve-web" in argv


def bench_view_memory(cfg: Config, steps: int, sets: list[str] = (), every_s: float = 5.0,
                      softarm: str | None = None, config: str | Path | None = None) -> dict:
    """Sample the served viewer's RSS over a ``softarm train --steps STEPS --view serve``
    (blocks for the run); ``config`` and ``sets`` go to the child as --config/--set, ``cfg``
    (the same, loaded) sizes the budget. Returns budget, ceiling, peak and samples (MiB, s)."""
    exe = softarm or str(Path(sys.executable).with_name("softarm"))
    if not Path(exe).exists():
        exe = shutil.which("softarm") or exe
    budget = frame_budget_bytes(cfg.view, (cfg.camera1, cfg.camera2))
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [exe, "train", "--steps", str(steps), "--out", str(Path(tmp) / "run.mcap"),
               "--view", "serve",
               "--set", f"view.web_port={_free_port()}", "--set", f"view.grpc_port={_free_port()}"]
        if config is not None:
            cmd += ["--config", str(config)]
        for s in sets:
            cmd += ["--set", s]
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        viewer = None
        samples: list[tuple[float, float]] = []
        while proc.poll() is None:
            if viewer is None:
                viewer = next((c for c in _children(proc.pid) if _is_rerun(c)), None)
            if viewer is not None:
                rss = _rss_bytes(viewer)
                if rss is not None:
                    samples.append((round(time.monotonic() - t0, 1), round(rss / MIB, 1)))
            time.sleep(every_s if viewer is not None else 0.2)
        err = proc.stderr.read() if proc.stderr else ""
    peak = max((r for _, r in samples), default=None)
    return {"steps": steps, "exit_code": proc.returncode, "seconds": round(time.monotonic() - t0, 1),
            "budget_mib": round(budget / MIB, 1), "ceiling_mib": round(1.25 * budget / MIB, 1),
            "peak_rss_mib": peak, "within_ceiling": peak is not None and peak <= 1.25 * budget / MIB,
            "samples": len(samples), "last_samples": samples[-5:],
            "every_20th_sample": samples[::20],
            "stderr_tail": err.strip().splitlines()[-1:] if proc.returncode else []}
