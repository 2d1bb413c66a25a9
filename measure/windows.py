"""Per-window numbers of training recordings: mean fine moves and the medians of the
coarse error (px), final error (px) and final error (mm, ground truth) per step window.

    python measure/windows.py RUN.mcap [RUN2.mcap ...]

The pilots that chose neural-map+'s components were compared with it (README).
Blocks on reading."""
import sys, numpy as np
from softarm_cli.record.reader import open_recording
from softarm_cli.record import events as ev
for path in sys.argv[1:]:
    rec = open_recording(path)
    S = [e for e in rec.events([ev.StepSummary])]
    t = np.array([s.step for s in S]); f = np.array([s.fine_moves for s in S]); c = np.array([s.coarse_error_px for s in S]); fe = np.array([s.final_error_px for s in S])
    mm = np.array([s.final_error_mm if s.final_error_mm is not None else np.nan for s in S])
    out = []
    for a, b in [(0,100),(100,250),(250,600),(600,1000),(250,1500),(1000,1500)]:
        k = (t >= a) & (t < b)
        if k.sum(): out.append(f"{a}-{b}: fm {f[k].mean():.2f} ce {np.median(c[k]):.2f} fe {np.median(fe[k]):.2f} mm {np.nanmedian(mm[k]):.2f}")
    print(path, len(S), " | ".join(out))
