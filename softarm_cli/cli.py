"""The `softarm` command: parses options, loads the config, builds and calls. No logic.

Every SoftarmError becomes one line on stderr (``error: ...``; after a fault mid-run
also the arm's safe state and what was recorded, a line each) and exit code 2; nothing
else is caught. So does every usage error of the command line itself (a misspelt
option, a value out of range or of the wrong type, a missing argument:
:class:`_OneLineErrors`, once for every command), and an argument that is not valid
UTF-8. Results go to stdout, progress and warnings to stderr (``ui``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import re
import sys
from pathlib import Path
from typing import List, Optional

import typer
from typer import _click as click

from softarm_cli.config import Config, dump_toml, load_config
from softarm_cli.errors import Interrupted, SoftarmError, UsageError, message_lines



class _OneLineErrors(typer.core.TyperGroup):
    """The `softarm` group: a usage error of any command is one line, ``error: softarm
    CMD: what was wrong; see `softarm CMD --help```, exit code 2 (click's own is a usage
    line, a hint and an ``Error:`` line); an argument that is not valid UTF-8 is refused
    before any command runs (the recordings keep their command line and paths as text)."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,
             **extra):
        argv = list(sys.argv[1:] if args is None else args)
        prog_name = "softarm"  # also under `python -m softarm_cli` and a test's runner
        # Rerun's SDK reports its own failures (a full disk: three lines) through Rust's
        # logger, which reads RUST_LOG once, when rerun is first imported; softarm says
        # each of them in its one line, so the SDK's stay off unless RUST_LOG is set
        os.environ.setdefault("RUST_LOG", "off")
        if not standalone_mode:
            return super().main(argv, prog_name, complete_var, standalone_mode, **extra)
        bad = next((a for a in argv if not _utf8(a)), None)
        if bad is not None:
            shown = os.fsencode(bad).decode("utf-8", "backslashreplace")
            typer.echo(f"error: {shown}: not valid UTF-8; softarm keeps paths as text in its "
                       "recordings, so rename it (or its folder) to a UTF-8 name", err=True)
            sys.exit(2)
        try:
            rv = super().main(argv, prog_name, complete_var, standalone_mode=False, **extra)
        except click.exceptions.NoArgsIsHelpError as exc:
            exc.show()  # the help text, as asked for by giving nothing
            sys.exit(exc.exit_code)
        except click.exceptions.ClickException as exc:
            ctx = getattr(exc, "ctx", None)
            path = ctx.command_path if ctx is not None else prog_name
            where, hint = f"{path}: ", f"; see `{path} --help`"
            text = " ".join(exc.format_message().split()).rstrip(".")
            typer.echo(f"error: {where}{text}{hint}", err=True)
            sys.exit(2 if isinstance(exc, click.exceptions.UsageError) else exc.exit_code)
        except typer.Abort:
            typer.echo("stopped", err=True)
            sys.exit(130)
        sys.exit(rv if isinstance(rv, int) else 0)


def _utf8(arg: str) -> bool:
    try:
        arg.encode("utf-8")
    except UnicodeEncodeError:  # undecodable bytes arrive as lone surrogates
        return False
    return True


def _config_max(section: str, key: str) -> int:
    """The largest value the config allows for ``section.key`` (so an option that sets it
    has the same bound)."""
    table = getattr(Config(), section)
    return next(f.metadata["max"] for f in dataclasses.fields(table) if f.name == key)


STEPS_MAX = _config_max("run", "steps")
GRASP_STEPS_MAX = _config_max("grasp", "steps")

# rich_markup_mode=None: help without boxes drawn across the terminal
_PLAIN = dict(no_args_is_help=True, rich_markup_mode=None)
app = typer.Typer(help="Learned visuo-motor control of a pneumatic robot arm (SoftArm).",
                  pretty_exceptions_enable=False, add_completion=False, cls=_OneLineErrors,
                  **_PLAIN)
config_app = typer.Typer(help="Show the effective configuration.", **_PLAIN)
arm_app = typer.Typer(help="Drive the arm by hand.", **_PLAIN)
bench_app = typer.Typer(help="Benchmarks that print numbers.", **_PLAIN)
app.add_typer(config_app, name="config")
app.add_typer(arm_app, name="arm")
app.add_typer(bench_app, name="bench")
grasp_app = typer.Typer(help="The grasping task of section IV: position and orientation.",
                        **_PLAIN)
app.add_typer(grasp_app, name="grasp")
check_app = typer.Typer(help="Check an installed part against its contract.", **_PLAIN)
app.add_typer(check_app, name="check")

ConfigOpt = typer.Option(None, "--config", "-c", help="TOML config (default: the paper's "
                         "position experiment, configs/paper-position.toml)")
SetOpt = typer.Option(None, "--set", help="override one key: section.key=value (repeatable)")
ViewOpt = typer.Option(None, "--view", help="live Rerun view: spawn, serve or save:PATH.rrd")
ForceOpt = typer.Option(False, "--force", help="overwrite an existing .rrd (a recording is "
                        "never overwritten)")


def _warn(text: str) -> None:
    """A warning: one line on stderr (plain, so paths with brackets print as they are)."""
    typer.echo(f"warning: {text}", err=True)


ArmOpt = typer.Option(None, "--arm", help="sim or serial (sets arm.backend)")
PortOpt = typer.Option(None, "--port", help="serial port of the units, or five joined by commas, "
                       "one per unit (sets arm.port)")
Cam1Opt = typer.Option(None, "--camera1", help="camera 1: device index, video file or stream URL "
                       "(sets camera1.source)")
Cam2Opt = typer.Option(None, "--camera2", help="camera 2 (sets camera2.source)")


def _arm_sets(arm: Optional[str], port: Optional[str], camera1: Optional[str],
              camera2: Optional[str]) -> list[str]:
    """--arm/--port/--camera1/--camera2 as --set overrides (the config stays the one truth)."""
    sets = []
    if arm is not None:
        sets.append(f"arm.backend={json.dumps(arm)}")
    if port is not None:
        ports = [p.strip() for p in port.split(",")]
        if len(ports) not in (1, 5) or not all(ports):
            raise UsageError(f"--port {port!r}: give one port, or five joined by commas "
                             "(one per unit)")
        sets.append(f"arm.port={json.dumps(ports[0] if len(ports) == 1 else ports)}")
    for i, src in ((1, camera1), (2, camera2)):
        if src is not None:
            sets.append(f"camera{i}.source={json.dumps(src)}")
    return sets


def friendly(fn):
    """Turn SoftarmError into one line and exit code 2 (the only place that does)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Interrupted as exc:
            typer.echo(f"stopped {exc}", err=True)
            raise typer.Exit(128 + exc.signum) from None
        except SoftarmError as exc:
            for line in message_lines(exc):  # the cause; a run's safe state and recording
                typer.echo(line, err=True)
            raise typer.Exit(2) from None

    return wrapper


def _cfg(config: Optional[Path], sets: Optional[List[str]], extra: list[str] = ()) -> Config:
    return load_config(config, list(sets or []) + list(extra), warn=_warn)


def _existing(path: Path, what: str = "recording") -> Path:
    if not path.exists():
        raise UsageError(f"{path}: no such {what}")
    if path.is_dir():
        raise UsageError(f"{path}: is a folder, expected a {what} file")
    return path


# ----------------------------------------------------------------------------- config
@config_app.command("show")
@friendly
def config_show(config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt) -> None:
    """Print the complete effective configuration as TOML (it loads back to the same)."""
    typer.echo(dump_toml(_cfg(config, set_)), nl=False)


# ----------------------------------------------------------------------------- train
@app.command()
@friendly
def train(config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt,
          steps: Optional[int] = typer.Option(None, "--steps", min=1, max=STEPS_MAX,
                                              help="train up to this step (default run.steps)"),
          seed: Optional[int] = typer.Option(None, "--seed", min=0, help="random seed"),
          out: Optional[Path] = typer.Option(None, "--out", help="recording to write (.mcap)"),
          resume: Optional[Path] = typer.Option(None, "--resume",
                                                help="continue this recording's run in a new file"),
          at_step: Optional[int] = typer.Option(None, "--at-step", min=1,
                                                help="with --resume: continue from the network "
                                                     "snapshot before this step, not the last"),
          rest_s: float = typer.Option(0.0, "--rest-s", min=0.0,
                                       help="with --resume: the arm rests this long first, s "
                                            "(3600: the paper's one-hour pause; at most 7 days)"),
          view: Optional[str] = ViewOpt, force: bool = ForceOpt, arm: Optional[str] = ArmOpt,
          port: Optional[str] = PortOpt, camera1: Optional[str] = Cam1Opt,
          camera2: Optional[str] = Cam2Opt) -> None:
    """Learn position control on the arm, recording everything to one MCAP file."""
    from softarm_cli import runner, ui

    extra = [f"run.seed={seed}"] if seed is not None else []
    arm_sets = _arm_sets(arm, port, camera1, camera2)
    cfg = _cfg(config, set_, extra + arm_sets)
    if resume is not None:
        _existing(resume)
        if arm_sets:
            raise UsageError("--resume uses the recorded config; --arm, --port and --camera1/2 "
                             "cannot change it")
        if config is not None or set_ or seed is not None:
            raise UsageError("--resume uses the recorded config and random state; drop --config, "
                             "--set and --seed")
    elif at_step is not None or rest_s > 0:
        raise UsageError("--at-step and --rest-s continue a recorded run; give it with "
                         "--resume RUN.mcap")
    result = runner.run_train(cfg, out, resume, steps, view, sys.argv,
                              progress_factory=lambda total, first: ui.StepProgress(total, first),
                              say=ui.say, warn=_warn, force=force,
                              at_step=at_step, rest_s=rest_s)
    _print_run(result, 250)


def _print_run(result, long_window: int, grasp: bool = False) -> None:
    """What a training run prints at its end: windows of its steps (``long_window`` for
    runs of more than 2 windows of it, else 50), a grasp run's last 100 steps beside
    the paper, and where it was recorded; exit code 1 when nothing was."""
    from softarm_cli import report, ui

    if result.removed:
        typer.echo(f"stopped before the first learning step: nothing recorded ({result.out} "
                   "removed)", err=True)
        raise typer.Exit(1)
    table = report.step_table(result.outcome.summaries)
    size = long_window if table["step"].size > 2 * long_window else 50
    ui.out(ui.windows_table(report.windows(table, size), f"{result.out}"))
    if grasp and table["step"].size:
        ui.out(ui.dict_table(report.grasp_stats(table),
                                       "the last 100 steps (paper IV: ~1 px, ~2 px, ~2 deg)"))
    state = "stopped early" if result.outcome.interrupted else "done"
    ui.out(f"{state}: steps {result.outcome.first_step}..{result.outcome.next_step - 1}"
           f" recorded to {result.out}")


# ----------------------------------------------------------------------------- grasp
@grasp_app.command("train")
@friendly
def grasp_train(config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt,
                steps: Optional[int] = typer.Option(None, "--steps", min=1, max=GRASP_STEPS_MAX,
                                                    help="learning steps (default grasp.steps)"),
                seed: Optional[int] = typer.Option(None, "--seed", min=0, help="random seed"),
                out: Optional[Path] = typer.Option(None, "--out",
                                                   help="recording to write (.mcap)"),
                view: Optional[str] = ViewOpt, force: bool = ForceOpt,
                arm: Optional[str] = ArmOpt, port: Optional[str] = PortOpt,
                camera1: Optional[str] = Cam1Opt, camera2: Optional[str] = Cam2Opt) -> None:
    """Learn position and orientation together (paper IV), recording to one MCAP file."""
    from softarm_cli import runner, ui

    extra = [f"run.seed={seed}"] if seed is not None else []
    cfg = _cfg(config, set_, extra + _arm_sets(arm, port, camera1, camera2))
    result = runner.run_grasp_train(cfg, out, steps, view, sys.argv,
                                    progress_factory=lambda total, first:
                                    ui.StepProgress(total, first, "grasp train"),
                                    say=ui.say, force=force)
    _print_run(result, 100, grasp=True)


@grasp_app.command("demo")
@friendly
def grasp_demo(net: Optional[Path] = typer.Option(None, "--net",
                                                  help="a `softarm grasp train` recording "
                                                       "(default: the newest DATE-TIME-grasp.mcap in "
                                                       "run.out_dir)"),
               trials: int = typer.Option(20, "--trials", min=1, help="grasp trials"),
               seed: int = typer.Option(1, "--seed", min=0, help="seed of the placements"),
               out: Optional[Path] = typer.Option(None, "--out",
                                                  help="recording to write (.mcap)"),
               view: Optional[str] = ViewOpt, force: bool = ForceOpt,
               set_: Optional[List[str]] = SetOpt, arm: Optional[str] = ArmOpt,
               port: Optional[str] = PortOpt, camera1: Optional[str] = Cam1Opt,
               camera2: Optional[str] = Cam2Opt,
               yes: bool = typer.Option(False, "--yes", "-y",
                                        help="ask nobody: an emulated or automated workcell "
                                             "places and removes the cylinder (serial arm)"),
               workcell_url: Optional[str] = typer.Option(
                   None, "--workcell-url", help="the workcell's control channel, e.g. the one "
                   "`softarm emulate --workcell` prints (sets workcell.control_url)"),
               mishaps: Optional[str] = typer.Option(
                   None, "--mishaps", help="deliberate mishaps taken in turn, for checking the "
                   "cameras' judgement: none, knock, drop, beside (comma-separated)")) -> None:
    """Find a cylinder with both cameras, grasp it with the learned networks, lift and hold it;
    the cameras judge each trial. Prints the success rate and every failure's cause.

    With --arm serial a person places the cylinder at the prompts, trial by trial, and
    takes it out of the gripper after the hold (--yes: nobody is asked)."""
    from softarm_cli import runner, ui

    if net is None:
        net = _newest_grasp_run()
    _existing(net)
    sets = list(set_ or []) + _arm_sets(arm, port, camera1, camera2)
    if workcell_url is not None:
        sets.append(f"workcell.control_url={json.dumps(workcell_url)}")

    def said(r) -> None:
        ui.out(ui.grasp_trial_line(r))

    operator = None
    if not yes:
        from softarm_cli.operator import OperatorWorkcell
        from softarm_cli.sessions.grasp import GraspNetworks

        def operator(arm_, cfg_, truth, restore, stop):
            neurons = GraspNetworks.from_arrays(cfg_, restore).position.w
            return OperatorWorkcell(arm_, cfg_, ui.ask, neurons, truth, stop)

    result = runner.run_grasp_demo(net, trials, seed, out, view, sys.argv, say=ui.say,
                                   warn=_warn, force=force, overrides=sets, on_trial=said,
                                   mishaps=_commas(mishaps) if mishaps else (),
                                   operator=operator)
    if result.removed:
        typer.echo(f"stopped before the first trial: nothing recorded ({result.out} removed)",
                   err=True)
        raise typer.Exit(1)
    ui.out(ui.grasp_demo_summary(result.outcome.results, result.out))
    if result.outcome.interrupted:
        ui.out(f"stopped early: trials {result.outcome.first_step}.."
               f"{result.outcome.next_step - 1} recorded to {result.out}")


def _newest_grasp_run() -> Path:
    """The newest recording `softarm grasp train` named itself in run.out_dir
    (DATE-TIME-grasp.mcap, or DATE-TIME-grasp-N.mcap; see output.create_unique)."""
    folder = Path(load_config().run.out_dir)
    runs = sorted((p for p in folder.glob("*-grasp*.mcap")
                   if re.fullmatch(r"\d{8}-\d{6}-grasp(-\d+)?\.mcap", p.name)),
                  key=lambda p: (p.stat().st_mtime, p.name))
    if not runs:
        raise UsageError(f"no `softarm grasp train` recording in {folder}/; run `softarm grasp "
                         "train` first or give --net RUN.mcap")
    return runs[-1]


# ----------------------------------------------------------------------------- evaluate
@app.command()
@friendly
def evaluate(run: Path = typer.Argument(..., help="a recording of `softarm train` or "
                                        "`softarm grasp train`"),
             targets: int = typer.Option(100, "--targets", min=1, help="fresh targets"),
             seed: int = typer.Option(12345, "--seed", min=0, help="seed of the targets"),
             start: str = typer.Option("target", "--start",
                                       help="posture before the coarse move: target or random"),
             as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
             warm_up: int = typer.Option(0, "--warm-up", min=0,
                                         help="targets reached first, not counted (warms "
                                              "the tubes as training did)"),
             rest_s: float = typer.Option(0.0, "--rest-s", min=0.0,
                                          help="then hold still this long, s (3600: the "
                                               "paper's one-hour pause; at most 7 days)"),
             view: Optional[str] = ViewOpt, force: bool = ForceOpt, arm: Optional[str] = ArmOpt,
             port: Optional[str] = PortOpt, camera1: Optional[str] = Cam1Opt,
             camera2: Optional[str] = Cam2Opt) -> None:
    """Reach fresh targets with a recording's final network, learning frozen (on the recorded
    arm, or the one --arm/--port/--camera1/--camera2 name)."""
    from softarm_cli import report, runner, ui

    if start not in ("target", "random"):
        raise UsageError(f"--start {start!r}: allowed target or random")
    _existing(run)
    progress = None if as_json else (lambda total, first: ui.StepProgress(total, first, "evaluate"))
    summaries = runner.run_evaluate(run, targets, seed, start, view, progress_factory=progress,
                                    say=ui.say, warm_up=warm_up, rest_s=rest_s,
                                    warn=_warn, force=force,
                                    overrides=_arm_sets(arm, port, camera1, camera2))
    stats = report.evaluation_stats(summaries)
    stats.update(start=start, warm_up=warm_up, rest_s=rest_s)
    if as_json:
        typer.echo(json.dumps(stats))
    else:
        ui.out(ui.dict_table(stats, f"evaluate {run} ({start} start)"))


# ----------------------------------------------------------------------------- report
@app.command("report")
@friendly
def report_cmd(run: Path = typer.Argument(..., help="a recording of `softarm train`, `softarm "
                                                  "grasp train` or `softarm grasp demo`"),
               out: Optional[Path] = typer.Option(None, "--out", help="folder for the figures "
                                                  "(default: RUN-report/ beside the recording; "
                                                  "in recordings/ git ignores it)"),
               as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
               compare: Optional[Path] = typer.Option(
                   None, "--compare", help="the run RUN was resumed from: compare their fine "
                   "moves over the steps both made")) -> None:
    """Draw the paper's figures 7, 8 and 9 (and 11 for a grasp run) from a recording and
    summarise it (for a grasp demo recording: its success table)."""
    from softarm_cli import report, ui
    from softarm_cli.record.reader import open_recording

    rec = open_recording(_existing(run))
    if compare is None and report.is_demo(rec):
        _demo_report(rec, as_json)
        return
    if compare is None and rec.run_info.get("kind") == "characterize":
        _characterize_report(rec, run, out, as_json)
        return
    base = open_recording(_existing(compare)) if compare is not None else None
    out_dir = out if out is not None else run.with_name(run.stem + "-report")
    # the comparison first: it refuses two runs without shared steps before any figure
    comparison = report.compare_runs(rec, base, out_dir) if base is not None else None
    result = report.build_report(rec, out_dir)
    if comparison is not None:
        result["comparison"] = comparison
        result["figures"].append(comparison["figure"])
    paths = result["figures"]
    for w in rec.warnings + (base.warnings if base is not None else []):
        _warn(w)
    if as_json:
        typer.echo(json.dumps(result))
    else:
        ui.out(ui.windows_table(result["windows"], str(run)))
        ui.out(ui.dict_table(result["headline"], "compared with the paper"))
        ui.out(ui.dict_table({k: result[k] for k in ("lost_lights", "active_neurons")},
                             "lost lights and neurons"))
        if "orientation_error_px" in result:
            keys = ("grasp_steps", "grasp_final_error_px", "orientation_error_px",
                    "orientation_error_deg", "grasp_mean_fine_moves")
            ui.out(ui.dict_table({k: result[k] for k in keys},
                                 "position and orientation (paper IV: ~1 px, ~2 px, "
                                 "~2 deg after 800 steps)"))
        if base is not None:
            comp = {k: v for k, v in result["comparison"].items() if k != "figure"}
            ui.out(ui.dict_table(comp, f"{run} beside {compare}"))
        for p in paths:
            ui.out(f"wrote {p}")


def _characterize_report(rec, run: Path, out: Optional[Path], as_json: bool) -> None:
    """`softarm report CHARACTERIZE.mcap`: the measurement's figure (Figs. 4-6, the
    workspace, the repeatability) drawn from its Measurement events, and its summary."""
    from softarm_cli import output
    from softarm_cli.characterize_figures import plot_characterization
    from softarm_cli.config import config_from_toml
    from softarm_cli.record.events import Measurement
    from softarm_cli.sessions.characterize import result_from_measurements

    result = result_from_measurements(list(rec.events(kinds=(Measurement,))))
    out_dir = out if out is not None else run.with_name(run.stem + "-report")
    png = out_dir / f"{result['kind']}.png"
    output.prepare_folder(png, "the report's figures")
    cfg = config_from_toml(rec.config_toml, f"{run} (recorded config)")
    try:
        plot_characterization(result["kind"], result, png, cfg)
    except OSError as exc:
        raise UsageError(output.os_error_line(exc, png, "the figure")) from None
    for w in rec.warnings:
        _warn(w)
    summary = {k: v for k, v in result.items() if not isinstance(v, list)}
    if as_json:
        typer.echo(json.dumps({**summary, "figures": [str(png)]}))
    else:
        from softarm_cli import ui

        ui.out(ui.dict_table(summary, f"{result['kind']} ({run.name})"))
        ui.out(f"wrote {png}")


def _demo_report(rec, as_json: bool) -> None:
    """`softarm report DEMO.mcap`: the grasp demo's success table."""
    from softarm_cli import report, ui

    result = report.demo_report(rec)
    for w in rec.warnings:
        _warn(w)
    if as_json:
        typer.echo(json.dumps(result))
        return
    ui.out(f"{'trial':>5} {'seed':>6}  {'result':19s} {'lift mm':>8} {'slip mm':>8} "
           f"{'moves':>5} {'pos px':>6} {'ori px':>6} {'found mm':>8}")
    def f(x, width: int, digits: int) -> str:
        return f"{'-':>{width}}" if x is None else f"{x:{width}.{digits}f}"

    for r in result["table"]:
        ui.out(f"{r['trial']:5d} {r['seed']:6d}  "
               f"{'ok' if r['success'] else r['cause']:19s} {f(r['lift_mm'], 8, 1)} "
               f"{f(r['slip_mm'], 8, 2)} {r['moves']:5d} "
               f"{f(r['position_error_px'], 6, 2)} {f(r['orientation_error_px'], 6, 2)} "
               f"{f(r['detection_error_mm'], 8, 2)}")
    k, n = result["successes"], result["trials"]
    ui.out(f"grasped {k}/{n} ({100.0 * k / max(n, 1):.0f} %, judged by "
           f"{' and '.join(result['judged_by']) or '-'})")
    summary = {key: result[key] for key in ("failures", "lift_mm", "slip_mm",
                                            "detection_error_mm", "redraws", "redraw_causes")
               if result[key]}
    if summary:
        ui.out(ui.dict_table(summary, "grasp demo"))
    a = result["agreement"]
    if a:
        cells = [c for c in a if c.startswith("cameras ")]
        ui.out(ui.dict_table({c: a[c] for c in cells},
                             f"the cameras' judgement against the ground truth: agree on "
                             f"{a['agree']}/{a['trials']} ({100.0 * a['agreement']:.1f} %)"))
        ui.out(ui.dict_table({m: f"{v['agree']}/{v['trials']}" for m, v in a["by_mishap"].items()},
                             "agreement by mishap"))


# ----------------------------------------------------------------------------- replay
@app.command()
@friendly
def replay(run: Path = typer.Argument(..., help="a recording to show in Rerun"),
           spawn: bool = typer.Option(False, "--spawn", help="open the Rerun viewer"),
           save: Optional[Path] = typer.Option(None, "--save", help="write an .rrd file"),
           serve: bool = typer.Option(False, "--serve", help="serve the web viewer on localhost"),
           web_port: int = typer.Option(9090, "--web-port", min=1, max=65535),
           grpc_port: int = typer.Option(9876, "--grpc-port", min=1, max=65535),
           force: bool = typer.Option(False, "--force", help="overwrite an existing .rrd")) -> None:
    """Show a recording again in Rerun (default: spawn where there is a display, else save)."""
    from softarm_cli.viz import replay as rp

    _existing(run)
    if sum([spawn, save is not None, serve]) > 1:
        raise UsageError("choose one of --spawn, --save and --serve")
    if spawn:
        mode = "spawn"
    elif save is not None:
        if save.suffix != ".rrd":
            raise UsageError(f"--save {save}: the Rerun view is an .rrd file, e.g. --save "
                             f"{save.with_suffix('.rrd')}")
        mode = f"save:{save}"
    elif serve:
        mode = "serve"
    else:
        mode = rp.default_replay_mode(run)
    def ready(result) -> None:  # before a served viewer blocks, say where it is
        for w in result.warnings:
            _warn(w)
        typer.echo(result.message)

    rp.replay(run, mode, web_port=web_port, grpc_port=grpc_port, on_ready=ready, force=force)


# ----------------------------------------------------------------------------- characterize
@app.command()
@friendly
def characterize(kind: str = typer.Argument(..., help="hysteresis, relaxation, drift, workspace "
                                            "or repeatability"),
                 joint: int = typer.Option(2, "--joint", help="joint 1..5"),
                 targets: Optional[int] = typer.Option(None, "--targets", help="workspace: "
                                                       "targets drawn (300); repeatability: "
                                                       "target postures (12)"),
                 dwell_s: Optional[float] = typer.Option(None, "--dwell-s", help="repeatability: "
                                                         "hold each start posture this long, s, "
                                                         "as a training step holds its previous "
                                                         "target (0)"),
                 out: Optional[Path] = typer.Option(None, "--out", help="recording to write "
                                                    "(.mcap)"),
                 config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt,
                 arm: Optional[str] = ArmOpt, port: Optional[str] = PortOpt,
                 camera1: Optional[str] = Cam1Opt, camera2: Optional[str] = Cam2Opt) -> None:
    """Measure the plant: the paper's figures 4 (hysteresis), 5 (relaxation) and 6 (drift),
    the target workspace (section III-C) in mm and px, or how repeatable a posture is
    reached directly or from below (repeatability); recorded to one MCAP file, whose
    figure `softarm report` draws. Prints the result's summary as JSON."""
    from softarm_cli import runner, ui

    cfg = _cfg(config, set_, _arm_sets(arm, port, camera1, camera2))
    summary, rec = runner.run_characterize(cfg, kind, joint, out, targets=targets,
                                           argv=sys.argv, say=ui.say, dwell_s=dwell_s)
    typer.echo(json.dumps(summary))
    ui.say(f"recorded to {rec}; `softarm report {rec}` draws its figure")


# ----------------------------------------------------------------------------- arm pose
@arm_app.command("pose")
@friendly
def arm_pose(pressures: str = typer.Option(..., "--pressures", "-p",
                                           help="tube-1 pressures in psi, joints 1.. (e.g. 30,42,44)"),
             out_dir: Path = typer.Option(Path("recordings/pose"), "--out-dir",
                                          help="folder for camera1.png and camera2.png"),
             config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt,
             view: Optional[str] = ViewOpt, force: bool = ForceOpt, arm: Optional[str] = ArmOpt,
             port: Optional[str] = PortOpt, camera1: Optional[str] = Cam1Opt,
             camera2: Optional[str] = Cam2Opt) -> None:
    """Move the arm to given pressures; print u, orientation and joint angles; save both frames."""
    from softarm_cli import runner, ui

    try:
        values = [float(x) for x in pressures.replace(" ", "").split(",") if x]
    except ValueError:
        raise UsageError(f"--pressures {pressures!r}: expected numbers separated by commas") from None
    info = runner.run_pose(_cfg(config, set_, _arm_sets(arm, port, camera1, camera2)), values,
                           out_dir, view, say=ui.say, force=force)
    typer.echo(json.dumps(info, indent=1))


# ----------------------------------------------------------------------------- serial
@app.command()
@friendly
def emulate(config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt,
            workcell: bool = typer.Option(False, "--workcell", help="host the grasp demo's "
                                          "cylinder and pedestal, with the control channel "
                                          "(sets emulator.workcell)")) -> None:
    """Serve the simulated arm on a pseudo-terminal (SDU protocol) and its cameras as MJPEG.

    Prints the device path (five joined by commas with emulator.lines = 5) and both
    camera URLs, one per line, and with --workcell the workcell control channel's base
    URL (docs/workcell-channel.md); runs until Ctrl-C or SIGTERM."""
    from softarm_cli.arm.factory import serve_emulator

    cfg = _cfg(config, set_, ["emulator.workcell=true"] if workcell else [])
    place = None
    if cfg.emulator.workcell:
        from softarm_cli.experiments import EXPERIMENTS

        place = EXPERIMENTS.get("grasp-demo").place  # the postures the networks learnt
    serve_emulator(cfg, say=lambda line: print(line, flush=True), place=place)


@app.command()
@friendly
def ports(as_json: bool = typer.Option(False, "--json", help="print one JSON list")) -> None:
    """List the serial ports on this machine (pyserial's list_ports)."""
    from softarm_cli.arm.factory import serial_ports

    found = serial_ports()
    if as_json:
        typer.echo(json.dumps(found))
    elif not found:
        typer.echo("no serial ports found (a USB adapter plugged in? `softarm emulate` makes one)",
                   err=True)
    for p in ([] if as_json else found):
        typer.echo(f"{p['device']}\t{p['description']}\t{p['hwid']}")


# ----------------------------------------------------------------------------- sweep
@app.command(no_args_is_help=True)
@friendly
def sweep(what: str = typer.Argument(..., metavar="SPEC.toml | report",
                                     help="a sweep spec to run, or `report`"),
          folder: Optional[Path] = typer.Argument(None, metavar="[DIR]",
                                                  help="with report: the sweep's folder"),
          out: Optional[Path] = typer.Option(None, "--out", help="folder of the trials' "
                                             "recordings (default: the spec's out_dir)"),
          scheduler: Optional[str] = typer.Option(None, "--scheduler", help="a Dask scheduler's "
                                                  "address, tcp://host:8786 (DIR must be shared "
                                                  "storage); default: a LocalCluster here"),
          workers: Optional[int] = typer.Option(None, "--workers", min=1, help="LocalCluster "
                                                "worker processes (default: one per core)"),
          changes: Optional[list[str]] = typer.Option(
              None, "--set", metavar="KEY=VALUE", help="a pilot of the spec: replace its "
              "seeds, retries, out_dir or a session.KEY (seeds=[1], session.steps=400); "
              "repeatable"),
          as_json: bool = typer.Option(False, "--json", help="report: print one JSON object"),
          plot: Optional[Path] = typer.Option(None, "--plot", help="report: the figure of fine "
                                              "moves per step over seeds (.png)"),
          coarse_plot: Optional[Path] = typer.Option(
              None, "--coarse-plot", help="report: the figure of the coarse-error "
              "distribution per variant, t > 250, pooled over seeds (.png)"),
          table: Optional[str] = typer.Option(
              None, "--table", metavar="controllers|learning|evaluate|pause",
              help="report: print one Markdown table (the docs' tables; controllers: "
              "training, evaluate and pause in one)")) -> None:
    """Run every trial (variant x seed) of SPEC.toml on Dask, or, as `sweep report DIR`,
    give per variant the mean ± sd over seeds read back from DIR's recordings."""
    if what == "report":
        if folder is None:
            raise UsageError("sweep report: give the sweep's folder, DIR")
        if out is not None or scheduler is not None or workers is not None or changes:
            raise UsageError("sweep report DIR takes --json, --table, --plot and "
                             "--coarse-plot only")
        if as_json and table is not None:
            raise UsageError("sweep report: --json or --table, not both")
        _sweep_report(folder, as_json, plot, table, coarse_plot)
        return
    if (folder is not None or as_json or plot is not None or table is not None
            or coarse_plot is not None):
        raise UsageError(f"sweep {what}: DIR, --json, --table, --plot and --coarse-plot "
                         "belong to `sweep report DIR`; "
                         "a spec takes --out, --scheduler, --workers and --set")
    if scheduler is not None and workers is not None:
        raise UsageError("--workers sizes the LocalCluster; with --scheduler the cluster "
                         "has its own workers")
    from softarm_cli import ui
    from softarm_cli.sweep import cluster
    from softarm_cli.sweep.spec import load_spec

    spec = load_spec(_existing(Path(what), "sweep spec"), changes or ())
    folder = out if out is not None else spec.out_dir
    with ui.TrialProgress(ui.say) as bar:
        results = cluster.run_sweep(spec, folder, scheduler, workers, say=ui.say,
                                    on_plan=bar.start, on_result=bar.update)
    failed = [r for r in results if r.status == "failed"]
    ui.out(ui.trials_table(results, folder))
    ui.out(f"{len(results) - len(failed)} of {len(results)} trials complete in "
           f"{folder}; `softarm sweep report {folder}` aggregates them")
    if failed:
        typer.echo(f"error: {len(failed)} trial(s) failed: "
                   + "; ".join(f"{r.variant} seed {r.seed}" for r in failed), err=True)
        raise typer.Exit(1)


def _sweep_report(folder: Path, as_json: bool, plot: Optional[Path],
                  table: Optional[str] = None, coarse_plot: Optional[Path] = None) -> None:
    from softarm_cli import ui
    from softarm_cli.sweep import aggregate

    if table is not None and table not in aggregate.TABLES:
        raise UsageError(f"--table {table!r}: allowed {', '.join(aggregate.TABLES)}")
    if plot is not None and coarse_plot is not None and plot.resolve() == coarse_plot.resolve():
        raise UsageError(f"--plot and --coarse-plot both name {plot}; give two files")
    result = aggregate.sweep_report(folder)
    text = aggregate.markdown_table(result, table) if table is not None else None
    wrote = []
    if plot is not None:
        result["figure"] = str(aggregate.draw_fine_moves(result, plot))
        wrote.append(plot)
    if coarse_plot is not None:
        result["coarse_figure"] = str(aggregate.draw_coarse_errors(result, coarse_plot))
        wrote.append(coarse_plot)
    for w in result["warnings"]:
        _warn(w)
    if text is not None:
        typer.echo(text)
        for p in wrote:  # stdout is the table alone, to paste into the docs
            typer.echo(f"wrote {p}", err=True)
    elif as_json:
        typer.echo(json.dumps(result))
    else:
        ui.out(ui.sweep_table(result))
        for p in wrote:
            ui.out(f"wrote {p}")


# ----------------------------------------------------------------------------- check, run
@check_app.command("controller")
@friendly
def check_controller(name: str = typer.Argument(..., help="an installed controller kind"),
                     steps: int = typer.Option(40, "--steps", min=4, help="learning steps of "
                                               "the short real run"),
                     config: Optional[Path] = ConfigOpt,
                     set_: Optional[List[str]] = SetOpt) -> None:
    """The controller contract, one line per check: same seed same moves, exact snapshots,
    no I/O, never a target's pressures, and a short real run on the simulated arm learns.
    Exit code 0 only when every check holds."""
    from softarm_cli import check

    # the short run: fine moves from the first step at a fixed tolerance, no frames
    sets = [f"controller.kind={json.dumps(name)}", "tolerance.amplitude_px=0",
            "tolerance.floor_px=3.0", "fine.max_moves=10", "record.frames=none"]
    cfg = _cfg(config, sets + list(set_ or []))

    def say(line) -> None:
        typer.echo(f"{'ok  ' if line.ok else 'FAIL'}  {line.name}: {line.detail}")

    lines = check.check_controller(name, cfg, steps, say=say)
    failed = [line for line in lines if not line.ok]
    typer.echo(f"controller {name}: " + ("every check holds" if not failed else
                                         f"{len(failed)} of {len(lines)} checks fail"))
    if failed:
        raise typer.Exit(1)


@app.command("run")
@friendly
def run_cmd(name: str = typer.Argument(..., help="an installed experiment (train, grasp-train "
                                       "or a plug-in's)"),
            steps: Optional[int] = typer.Option(None, "--steps", min=1,
                                                help="steps (default run.steps)"),
            seed: Optional[int] = typer.Option(None, "--seed", min=0, help="random seed"),
            out: Optional[Path] = typer.Option(None, "--out", help="recording to write (.mcap)"),
            config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt,
            view: Optional[str] = ViewOpt, force: bool = ForceOpt) -> None:
    """Run any installed experiment from a fresh start through the one run loop, recording
    to one MCAP file (`softarm train` is `softarm run train`)."""
    from softarm_cli import runner, ui
    from softarm_cli.experiments import EXPERIMENTS

    from softarm_cli.record.events import StepSummary

    EXPERIMENTS.get(name)  # an unknown name: one line with the installed ones
    cfg = _cfg(config, set_, [f"run.seed={seed}"] if seed is not None else [])
    total = steps if steps is not None else cfg.run.steps
    with ui.StepProgress(total, 0, name) as bar:
        # the bar draws a step's summary; an experiment's other results do not show
        result = runner.run_experiment(
            cfg, name, total, out=out, view=view,
            info=runner.run_info(name, sys.argv, cfg.run.seed), say=ui.say,
            force=force, on_step=lambda r: bar.update(r) if isinstance(r, StepSummary) else None)
    if result.removed:
        typer.echo(f"stopped before the first step: nothing recorded ({result.out} removed)",
                   err=True)
        raise typer.Exit(1)
    o = result.outcome
    state = "stopped early" if o.interrupted else "done"
    ui.out(f"{state}: {name} steps {o.first_step}..{o.next_step - 1} recorded to {result.out}")


# ----------------------------------------------------------------------------- bench
@bench_app.command("observe")
@friendly
def bench_observe(n: int = typer.Option(200, "--n", min=1, help="observations"),
                  config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt) -> None:
    """Observations per second (settle + render both cameras + detect), time split."""
    from softarm_cli.benchmarks import bench_session as bench

    typer.echo(json.dumps(bench.bench_observe(_cfg(config, set_), n), indent=1))


@bench_app.command("train")
@friendly
def bench_train(steps: int = typer.Option(100, "--steps", min=1, max=STEPS_MAX),
                config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt) -> None:
    """Learning steps per second with recording on, time split."""
    from softarm_cli.benchmarks import bench_session as bench

    typer.echo(json.dumps(bench.bench_train(_cfg(config, set_), steps), indent=1))


@bench_app.command("sweep")
@friendly
def bench_sweep(trials: int = typer.Option(4, "--trials", min=1),
                steps: int = typer.Option(200, "--steps", min=1, max=STEPS_MAX),
                workers: str = typer.Option("1,2", "--workers", help="LocalCluster sizes to "
                                            "compare, joined by commas (the first is the base)"),
                config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt) -> None:
    """The same sweep on 1 and on 2 worker processes: wall time, speedup, peak RSS per worker."""
    from softarm_cli.benchmarks.bench_sweep import bench_sweep as bs

    try:
        counts = tuple(int(x) for x in workers.split(","))
    except ValueError:
        counts = ()
    if not counts or min(counts) < 1:
        raise UsageError(f"--workers {workers!r}: expected worker counts >= 1 joined by commas")
    typer.echo(json.dumps(bs(_cfg(config, set_), trials, steps, counts), indent=1))


@bench_app.command("replay")
@friendly
def bench_replay(run: Path = typer.Argument(...)) -> None:
    """Camera frames per second of replaying a recording into an .rrd file."""
    from softarm_cli.benchmarks.bench_replay import bench_replay as br

    typer.echo(json.dumps(br(_existing(run)), indent=1))


@bench_app.command("overhead")
@friendly
def bench_overhead(steps: int = typer.Option(300, "--steps", min=1),
                   config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt) -> None:
    """Train ms per step against bare observations: the issue's mix (1 target-sized a step,
    the rest fine-sized; ratio) and the run's own commands replayed on a fresh arm, the
    same physics steps (ratio_replayed, and its CPU ratio)."""
    from softarm_cli.benchmarks.bench_video import bench_overhead as bo

    typer.echo(json.dumps(bo(_cfg(config, set_), steps), indent=1))


@bench_app.command("video")
@friendly
def bench_video(run: Path = typer.Argument(..., help="a recording made with record.frames=png"),
                crf: str = typer.Option("18,22,24,26", "--crf", help="CRFs, joined by commas"),
                preset: str = typer.Option("ultrafast", "--preset", help="x264 presets, by commas"),
                gop: int = typer.Option(250, "--gop", min=1)) -> None:
    """H.264 settings on a recording's frames: bytes, encode ms, PSNR, light shift (px)."""
    from softarm_cli.benchmarks.bench_video import bench_video as bv

    try:
        settings = [dict(crf=int(c), preset=p.strip(), gop=gop)
                    for c in crf.split(",") for p in preset.split(",")]
    except ValueError:
        raise UsageError(f"--crf {crf!r}: expected integers joined by commas") from None
    for row in bv(_existing(run), settings):
        typer.echo(json.dumps(row))


@bench_app.command("view-memory")
@friendly
def bench_view_memory(steps: int = typer.Option(3000, "--steps", min=1, max=STEPS_MAX),
                      every: float = typer.Option(5.0, "--every", min=0.1,
                                                  help="seconds between RSS samples"),
                      config: Optional[Path] = ConfigOpt,
                      set_: Optional[List[str]] = SetOpt) -> None:
    """RSS of the served Rerun viewer over a `softarm train --view serve`, MiB."""
    from softarm_cli.benchmarks.bench_view_memory import bench_view_memory as bvm

    typer.echo(json.dumps(bvm(_cfg(config, set_), steps, list(set_ or []), every,
                              config=config), indent=1))


@bench_app.command("pause")
@friendly
def bench_pause(steps: int = typer.Option(1000, "--steps", min=1, max=STEPS_MAX,
                                          help="training steps before the pause"),
                after: int = typer.Option(100, "--after", min=1, max=STEPS_MAX,
                                          help="steps of each continuation"),
                rest_s: float = typer.Option(3600.0, "--rest-s", min=0.0,
                                             max=7 * 24 * 3600.0,  # runner.MAX_REST_S
                                             help="the rest, s (at most 7 days)"),
                config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt) -> None:
    """The one-hour pause (III-C): fine moves after STEPS steps, straight on or after a rest."""
    from softarm_cli import ui
    from softarm_cli.benchmarks.bench_pause import bench_pause as bp

    typer.echo(json.dumps(bp(_cfg(config, set_), steps, after, rest_s, say=ui.say), indent=1))


@bench_app.command("recording")
@friendly
def bench_recording(observations: int = typer.Option(600, "--observations", min=1),
                    frames: str = typer.Option("video,png", "--frames",
                                               help="record.frames values, joined by commas"),
                    scenes: str = typer.Option("scene,noise", "--scenes", help="scene "
                                               "(rendered-like), noise, by commas")) -> None:
    """The MCAP recorder and reader alone: ms per observation written, frames/s read."""
    from softarm_cli import ui
    from softarm_cli.benchmarks.bench_recording import bench_recording as br

    for row in br(observations, _commas(frames), _commas(scenes), say=ui.say):
        typer.echo(json.dumps(row))


@bench_app.command("vision")
@friendly
def bench_vision(postures: int = typer.Option(30, "--postures", min=0,
                                              help="random postures for the accuracy (0: none)"),
                 jitter: int = typer.Option(30, "--jitter", min=0,
                                            help="random postures for the jitter (0: none)"),
                 frames: int = typer.Option(10, "--frames", min=3,
                                            help="frames per jitter posture"),
                 wrist_psi: float = typer.Option(10.0, "--wrist-psi", min=0.0, help="accuracy: "
                                                 "the wrist within +- this of home (0: at home)"),
                 seed: int = typer.Option(2024, "--seed", help="of the postures"),
                 n: int = typer.Option(200, "--n", min=1, help="calls timed"),
                 config: Optional[Path] = ConfigOpt, set_: Optional[List[str]] = SetOpt) -> None:
    """Light detection on simulator frames: us per frame, centroid error (px), u's jitter."""
    from softarm_cli import ui
    from softarm_cli.benchmarks.bench_vision import bench_vision as bv

    typer.echo(json.dumps(bv(_cfg(config, set_), postures, jitter, frames, wrist_psi, seed, n,
                             say=ui.say), indent=1))


@bench_app.command("serial-train")
@friendly
def bench_serial_train(steps: int = typer.Option(120, "--steps", min=1, max=STEPS_MAX),
                       seed: int = typer.Option(11, "--seed"),
                       config: Optional[Path] = ConfigOpt,
                       set_: Optional[List[str]] = SetOpt) -> None:
    """`train` on the emulated serial arm against the simulator directly (issue 10's rule)."""
    from softarm_cli import ui
    from softarm_cli.benchmarks.bench_serial_train import bench_serial_train as bst

    _cfg(config, set_)  # a bad config or --set: one line before anything runs
    typer.echo(json.dumps(bst(steps, seed, config, list(set_ or []), say=ui.say), indent=1))


def _commas(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def main() -> None:  # pragma: no cover - `python -m softarm_cli`
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
