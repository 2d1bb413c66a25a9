"""Sweep specs are checked whole before anything runs: the shipped specs load, every
mistake is one line on stderr with exit code 2, and nothing is written."""

from __future__ import annotations

import dataclasses

from pathlib import Path

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.config import config_from_toml, load_config, migrate, set_key
from softarm_cli.errors import ConfigError
from softarm_cli.sweep.spec import load_spec

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()

GOOD = """
seeds = [3, 4]
[session]
steps = 12
evaluate_targets = 2
[overrides]
"record.camera_frames" = false
[variants.paper]
[variants.small]
network.neurons = 20
[variants."wide+"]
"network.sigma" = 8.0
"""


def _spec(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_trials_are_variants_times_seeds_with_their_configs(tmp_path):
    spec = load_spec(_spec(tmp_path, GOOD))
    trials = spec.trials()
    assert [t.name for t in trials] == ["paper-seed3", "paper-seed4", "small-seed3",
                                        "small-seed4", "wide+-seed3", "wide+-seed4"]
    cfgs = [config_from_toml(t.config_toml) for t in trials]
    assert [c.run.seed for c in cfgs] == [3, 4] * 3
    assert all(c.run.steps == 12 and c.record.frames == "none" for c in cfgs)
    assert [c.network.neurons for c in cfgs] == [200, 200, 20, 20, 200, 200]
    assert cfgs[4].network.sigma == 8.0
    assert trials[0].stages() == ("train", "evaluate")
    assert trials[0].recording(tmp_path, "evaluate") == tmp_path / "paper-seed3-evaluate.mcap"
    assert spec.out_dir == Path("recordings/sweep-s")


def test_shipped_smoke_spec_loads():
    spec = load_spec(REPO / "configs" / "sweep-smoke.toml")
    trials = spec.trials()
    assert len(spec.variants) == 2 and len(spec.seeds) == 2 and len(trials) == 4
    assert spec.session.steps == 120 and spec.session.evaluate_targets > 0
    for t in trials:
        cfg = config_from_toml(t.config_toml)
        assert cfg.record.frames == "none"
        # it shows learning: the tolerance is at its floor well before the last 50 steps
        # (with the paper's schedule it is still ~100 px there and no fine move is made)
        from softarm_cli.control.schedules import tolerance_px

        assert tolerance_px(spec.session.steps - 50, cfg.tolerance) < 1.05 * cfg.tolerance.floor_px


def _keys(cfg) -> dict:
    """Every config key of a trial, flattened (section.key -> value)."""
    out = {}
    for sec in dataclasses.fields(cfg):
        value = getattr(cfg, sec.name)
        if dataclasses.is_dataclass(value):
            for f in dataclasses.fields(value):
                out[f"{sec.name}.{f.name}"] = getattr(value, f.name)
        else:
            out[sec.name] = value
    settings = cfg.controller.settings
    for f in dataclasses.fields(settings):
        out[f"controller.settings.{f.name}"] = getattr(settings, f.name)
    out.pop("controller.settings", None)
    return out


def test_shipped_coarse_spec_is_one_component_off_per_row():
    """configs/sweep-coarse.toml (issue 21 item 5): table-coarse and one ablation row per
    component; its table-coarse and table-approach rows are the controller table's very
    trials."""
    spec = load_spec(REPO / "configs" / "sweep-coarse.toml")
    assert len(spec.seeds) >= 5 and spec.session.steps == 1500
    cfgs = {t.variant: _keys(config_from_toml(t.config_toml)) for t in spec.trials()
            if t.seed == spec.seeds[0]}
    best = cfgs.pop("table-coarse")
    assert best == _keys(load_config(REPO / "configs" / "table-coarse.toml",
                                     ["record.frames=none", "run.seed=1", "run.steps=1500"]))
    s = "controller.settings."
    one_off = {"table-coarse-no-history": {s + "history_moves"},
               "table-coarse-linear": {s + "terms"},
               "table-coarse-wide-kernel": {s + "bandwidth"},
               "table-coarse-ridge-1": {s + "ridge"},
               "table-coarse-ridge-0.01": {s + "ridge"},
               "table-coarse-no-approach": {"approach.below_psi"},
               "table-coarse-below-24": {"approach.below_psi"},
               "table-coarse-gain-1.15": {s + "gain"},
               "table-coarse-no-forgetting": {s + "forget_pairs"}}
    for name, keys in one_off.items():
        assert {k for k in best if cfgs[name][k] != best[k]} == keys, name
    # its table-coarse and table-approach rows are the controller table's, trial for trial
    table = {(t.variant, t.seed): t.config_toml for t in load_spec(
        REPO / "configs" / "sweep-controllers.toml").trials()
        if t.variant in ("table-approach", "table-coarse")}
    shared = [t for t in spec.trials() if t.variant in ("table-approach", "table-coarse")]
    assert len(shared) == 10
    for t in shared:
        assert t.config_toml == table[(t.variant, t.seed)], t.name


def test_shipped_controllers_spec_is_every_kind_with_and_without_the_approach():
    """configs/sweep-controllers.toml, the controller table's one spec (issue 21): every
    kind direct and coming up from 16 psi below (its KIND-approach variant; neural-map+'s
    own row has the approach and its direct one is neural-map+-no-approach),
    neural-map+'s ablations and table-coarse, five seeds, with the evaluation and the
    pause."""
    spec = load_spec(REPO / "configs" / "sweep-controllers.toml")
    cfgs = {t.variant: config_from_toml(t.config_toml) for t in spec.trials()
            if t.seed == spec.seeds[0]}
    setup = {v: (c.controller.kind, c.approach.below_psi, c.approach.hold_s)
             for v, c in cfgs.items()}
    assert setup == {
        "neural-map": ("neural-map", 0.0, 0.25),
        "neural-map-approach": ("neural-map", 16.0, 0.25),
        "neural-map+": ("neural-map+", 16.0, 0.25),
        "neural-map+-no-approach": ("neural-map+", 0.0, 0.25),
        "neural-map+-no-jacobian-rate": ("neural-map+", 16.0, 0.25),
        "neural-map+-no-rate-floor": ("neural-map+", 16.0, 0.25),
        "neural-map+-no-anneal": ("neural-map+", 16.0, 0.25),
        "broyden": ("broyden", 0.0, 0.25), "broyden-approach": ("broyden", 16.0, 0.25),
        "table": ("table", 0.0, 0.25), "table-approach": ("table", 16.0, 0.25),
        "mlp": ("mlp", 0.0, 0.25), "mlp-approach": ("mlp", 16.0, 0.25),
        "broyden-region": ("broyden", 0.0, 0.25),
        "broyden-region-approach": ("broyden", 16.0, 0.25),
        "table-coarse": ("table", 16.0, 0.25)}
    # a kind's two rows differ in the approach alone, and mlp's and table's in their gain
    # too (1.5 makes up for the play of direct moves; from below the model's step is right)
    for kind in ("neural-map", "broyden", "table", "mlp", "broyden-region"):
        direct, below = cfgs[kind], cfgs[f"{kind}-approach"]
        if kind in ("mlp", "table"):
            assert (direct.controller.settings.gain, below.controller.settings.gain) == (1.5, 1.0)
            below = dataclasses.replace(below, controller=direct.controller)
        assert dataclasses.replace(below, approach=direct.approach) == direct, kind
    assert dataclasses.replace(cfgs["neural-map+"], approach=cfgs[
        "neural-map+-no-approach"].approach) == cfgs["neural-map+-no-approach"]
    # broyden's second variant: the Jacobian kept per region, at its tuning sweep's best
    # (4 cells per joint, Broyden's rate 0.25: configs/sweep-broyden.toml's row of them)
    tuning = load_spec(REPO / "configs" / "sweep-broyden.toml")
    best = next(config_from_toml(t.config_toml) for t in tuning.trials()
                if t.variant == "broyden-regions-4-rate-0.25")
    assert cfgs["broyden-region"].controller == best.controller
    assert (best.controller.settings.regions, best.controller.settings.rate) == (4, 0.25)
    assert cfgs["broyden"].controller.settings.regions == 1
    assert cfgs["broyden"].controller.settings.rate == 0.25  # the tuning's best for one Jacobian
    # mlp's rows replay 128 pairs an update, the best of configs/sweep-mlp.toml
    assert cfgs["mlp"].controller.settings.replay == cfgs["mlp-approach"].controller.settings.replay == 128
    assert spec.seeds == (1, 2, 3, 4, 5) and len(spec.trials()) == 80
    assert spec.session.steps == 1500 and spec.session.evaluate_targets == 200
    assert spec.session.pause_at_step == 1000 and spec.session.pause_rest_s == 3600


def test_shipped_parts_of_the_earlier_controller_table_are_in_it():
    """The earlier table's three parts (docs/controllers.md) are trials of today's
    controller table with the same configs, but for broyden's, which today's table runs
    at its tuned Broyden rate (0.25), and the table's direct row, at its tuned fine-move
    gain (1.5; configs/sweep-table.toml), and nothing else changed."""
    whole = load_spec(REPO / "configs" / "sweep-controllers.toml")
    parts = [load_spec(REPO / "configs" / n)
             for n in ("sweep-maps.toml", "sweep-ablations.toml", "sweep-baselines.toml")]
    want = {(t.variant, t.seed): t.config_toml for t in whole.trials()}
    got = [(t.variant, t.seed, t.config_toml) for p in parts for t in p.trials()]
    assert len(got) == len({(v, s) for v, s, _ in got}) == 40  # each in one part only
    tuning = {"broyden": ("rate", 1.0, 0.25), "table": ("gain", 1.0, 1.5)}
    assert all(want.get((v, s)) == c for v, s, c in got if v not in tuning)
    for v, s, c in got:
        if v in tuning:
            key, then, now = tuning[v]
            earlier, today = config_from_toml(c), config_from_toml(want[(v, s)])
            assert getattr(earlier.controller.settings, key) == then
            tuned = dataclasses.replace(earlier.controller.settings, **{key: now})
            assert today == dataclasses.replace(
                earlier, controller=dataclasses.replace(earlier.controller, settings=tuned))


def test_shipped_pause_stress_spec_changes_only_the_tubes_warm_softening():
    spec = load_spec(REPO / "configs" / "sweep-pause-stress.toml")
    default = load_config(REPO / "configs" / "paper-position.toml")
    cfgs = {t.variant: config_from_toml(t.config_toml) for t in spec.trials() if t.seed == 1}
    assert set(cfgs) == {"neural-map", "neural-map+", "neural-map+-no-rate-floor"}
    assert len(spec.seeds) >= 5 and spec.session.pause_at_step == 1000
    assert spec.session.pause_rest_s == 3600 and spec.session.pause_steps >= 50
    for c in cfgs.values():  # the stress: the plant's stiffening, 25 x rubber's, and
        # the warming limited to where a tube would have lost half its stiffness
        assert c.drift.softening_per_c == 25 * default.drift.softening_per_c
        assert c.drift.softening_per_c * c.drift.max_rise_c == pytest.approx(0.5)
        assert dataclasses.replace(c.drift, softening_per_c=default.drift.softening_per_c,
                                   max_rise_c=default.drift.max_rise_c) == default.drift
        assert c.plant == default.plant and c.arm == default.arm
    assert cfgs["neural-map+-no-rate-floor"].controller.settings.rate_floor == 0


@pytest.mark.parametrize("name", ["sweep-controllers.toml", "sweep-maps.toml",
                                  "sweep-ablations.toml"])
def test_each_ablation_row_switches_off_one_component_of_neural_map_plus(name):
    spec = load_spec(REPO / "configs" / name)
    def components(cfg):  # neural-map+'s settings, eq. (11)'s epsilon (0.1: the paper's)
        return {**dataclasses.asdict(cfg.controller.settings),  # and the approach
                "jacobian_rate": cfg.network.epsilon - 0.1, "approach": cfg.approach.below_psi}

    configs = {t.variant: components(config_from_toml(t.config_toml))
               for t in spec.trials() if t.seed == spec.seeds[0]}
    # the spec's own neural-map+ row, or (sweep-ablations) the defaults' neural-map+ at
    # the specs' epsilon
    plus = configs.get("neural-map+", components(load_config(
        None, ["controller.kind=neural-map+", "network.epsilon=0.3",
               "approach.below_psi=16"])))
    ablations = {v: c for v, c in configs.items() if v.startswith("neural-map+-no-")}
    assert ablations and (name == "sweep-ablations.toml" or {
        "neural-map+-no-approach", "neural-map+-no-jacobian-rate"} <= set(ablations))
    for variant, c in ablations.items():
        changed = {k for k in c if c[k] != plus[k]}
        assert len(changed) == 1, (variant, changed)
        assert c[changed.pop()] == 0  # every component's off value is 0


@pytest.mark.parametrize("text, needles", [
    ("colour = 1\n" + GOOD, ["unknown key 'colour'", "allowed"]),
    (GOOD.replace("seeds = [3, 4]", "seeds = []"), ["seeds", "one or more"]),
    (GOOD.replace("seeds = [3, 4]", "seeds = [3, 3]"), ["repeats a seed"]),
    (GOOD.replace("seeds = [3, 4]", "seeds = [1.5]"), ["seeds", "integers"]),
    (GOOD + "[variants.\"bad name\"]\n", ["variant name 'bad name'", "allowed"]),
    (GOOD + "[variants.x]\n\"network.neuronz\" = 3\n",
     ["variant 'x'", "unknown key 'network.neuronz'"]),
    (GOOD + "[variants.x]\n\"network.neurons\" = \"many\"\n",
     ["variant 'x'", "network.neurons", "integer"]),
    (GOOD + "[variants.x]\n\"arm.pressure_max_psi\" = 500\n",
     ["variant 'x'", "arm.pressure_max_psi", "out of range"]),
    (GOOD + "[variants.x]\n\"run.seed\" = 9\n", ["run.seed is set by the sweep"]),
    (GOOD + "[variants.x]\nneurons = 9\n", ["'neurons' is not a config key"]),
    (GOOD.replace("steps = 12", "steps = 0"), ["session.steps", "out of range"]),
    (GOOD.replace("steps = 12", "steps = 12\nevaluate_start = \"left\""),
     ["session.evaluate_start", "target, random"]),
    (GOOD.replace("steps = 12", "steps = 12\npause_at_step = 5"),
     ["pause_at_step = 5", "multiple of run.snapshot_every"]),
    ("retries = -1\n" + GOOD, ["retries"]),
    ("base = \"nowhere.toml\"\n" + GOOD, ["nowhere.toml is not a file"]),
    (GOOD.replace("[variants.paper]\n[variants.small]\nnetwork.neurons = 20\n"
                  "[variants.\"wide+\"]\n\"network.sigma\" = 8.0\n", ""), ["no variants"]),
    ("seeds = [1\n", ["not valid TOML"]),
])
def test_bad_spec_is_one_line_and_writes_nothing(tmp_path, text, needles):
    spec = _spec(tmp_path, text)
    out = tmp_path / "out"
    res = runner.invoke(app, ["sweep", str(spec), "--out", str(out)])
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in res.output
    assert str(spec) in err
    for n in needles:
        assert n in err, err
    assert not out.exists()


def test_bad_base_config_names_the_base(tmp_path):
    _spec(tmp_path, "[network]\nneurons = 1\n", "base.toml")
    spec = _spec(tmp_path, "base = \"base.toml\"\n" + GOOD)
    with pytest.raises(ConfigError, match="network.neurons: 1 is out of range"):
        load_spec(spec)


@pytest.mark.parametrize("args, needle", [
    (["sweep", "{missing}"], "no such sweep spec"),
    (["sweep", "report"], "give the sweep's folder"),
    (["sweep", "report", "{tmp}", "--workers", "2"],
     "takes --json, --table, --plot and --coarse-plot only"),
    (["sweep", "{spec}", "--json"], "belong to `sweep report DIR`"),
    (["sweep", "{spec}", "--coarse-plot", "c.png"], "belong to `sweep report DIR`"),
    (["sweep", "{spec}", "--table", "learning"], "belong to `sweep report DIR`"),
    (["sweep", "report", "{tmp}", "--json", "--table", "pause"], "--json or --table, not both"),
    (["sweep", "report", "{tmp}", "--table", "fig9"],
     "--table 'fig9': allowed learning, evaluate, pause"),
    (["sweep", "{spec}", "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"],
     "--workers sizes the LocalCluster"),
    (["sweep", "report", "{tmp}"], "holds no recording of a sweep trial"),
    (["sweep", "report", "{missing}"], "no such sweep folder"),
])
def test_bad_command_line_is_one_line(tmp_path, args, needle):
    spec = _spec(tmp_path, GOOD)
    subs = {"{spec}": str(spec), "{tmp}": str(tmp_path), "{missing}": str(tmp_path / "nope")}
    res = runner.invoke(app, [subs.get(a, a) for a in args])
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_unreachable_scheduler_is_one_line(tmp_path):
    spec = _spec(tmp_path, GOOD)
    res = runner.invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "o"),
                              "--scheduler", "tcp://127.0.0.1:9"])
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and "cannot reach a Dask scheduler" in err, err


def test_the_shipped_specs_name_todays_keys():
    """No shipped spec leans on the migration of older keys (``config.migrate`` has
    nothing to say about any variant's overrides), and every measured neural-map+ row
    (a variant named ``neural-map+...``) runs it as measured: eq. (11)'s epsilon 0.3
    (``network.epsilon``), but the row that switches that off."""
    specs = sorted((REPO / "configs").glob("sweep-*.toml"))
    assert len(specs) >= 8
    plus_rows = 0
    for path in specs:
        spec = load_spec(path)
        for v in spec.variants:
            data: dict = {}
            for key, value in spec.overrides + v.overrides:
                set_key(data, key.split("."), value, key)
            assert migrate(data) == [], f"{path.name}: variant {v.name}"
        for t in spec.trials():
            cfg = config_from_toml(t.config_toml)
            if cfg.controller.kind == "neural-map+" and t.variant.startswith("neural-map+"):
                plus_rows += 1
                want = 0.1 if t.variant.endswith("-no-jacobian-rate") else 0.3
                assert cfg.network.epsilon == want, f"{path.name}: {t.name}"
    assert plus_rows > 0


def test_the_shipped_neural_map_plus_config_is_the_measured_one():
    """configs/neural-map-plus.toml gives the controller and map of the controller
    table's neural-map+ row (configs/sweep-controllers.toml)."""
    from softarm_cli.config import load_config

    mine = load_config(REPO / "configs" / "neural-map-plus.toml")
    spec = load_spec(REPO / "configs" / "sweep-controllers.toml")
    row = next(config_from_toml(t.config_toml) for t in spec.trials()
               if t.variant == "neural-map+")
    assert mine.controller == row.controller and mine.network == row.network
    assert mine.approach == row.approach and mine.approach.below_psi == 16.0
    assert mine.network.epsilon == 0.3 and mine.controller.kind == "neural-map+"


def test_shipped_broyden_spec_loads_with_three_values_of_each_main_parameter():
    spec = load_spec(REPO / "configs" / "sweep-broyden.toml")
    cfgs = [config_from_toml(t.config_toml) for t in spec.trials() if t.seed == 1]
    # the tuning protocol of sweep-mlp.toml: 600 steps, no evaluation, no approach (the
    # controller table runs the best setting with and without it)
    mlp = load_spec(REPO / "configs" / "sweep-mlp.toml")
    assert len(spec.seeds) >= 5 and spec.session == mlp.session
    assert spec.session.steps == 600 and spec.session.evaluate_targets == 0
    assert all(c.controller.kind == "broyden" and c.record.frames == "none" for c in cfgs)
    assert all(c.approach.below_psi == 0 for c in cfgs)
    values = {k: {getattr(c.controller.settings, k) for c in cfgs}
              for k in ("explore_psi", "trust_psi", "reset_after", "regions", "rate")}
    assert all(len(v) >= 3 for v in values.values()), values
    assert {c.controller.settings.explore for c in cfgs} == {True, False}  # the ablation


def test_a_pilot_of_a_spec_changes_its_seeds_and_session_only():
    """`softarm sweep SPEC --set seeds=[1] --set session.steps=400`: the same variants,
    fewer seeds and steps, checked as the spec's own keys are."""
    path = REPO / "configs" / "sweep-controllers.toml"
    full = load_spec(path)
    pilot = load_spec(path, ["seeds=[1]", "session.steps=400", "session.pause_at_step=0",
                             "out_dir=pilots/controllers"])
    assert pilot.seeds == (1,) and pilot.session.steps == 400
    assert pilot.out_dir == Path("pilots/controllers")
    assert [v.name for v in pilot.variants] == [v.name for v in full.variants]
    assert len(pilot.trials()) == len(full.variants)
    for t in pilot.trials():
        assert config_from_toml(t.config_toml).run.steps == 400
    with pytest.raises(ConfigError, match="seeds"):
        load_spec(path, ["seeds=[]"])
    for bad in ("controller.kind=table", "variants.x=1", "steps=3"):
        with pytest.raises(ConfigError, match="session.KEY"):
            load_spec(path, [bad])


def test_only_some_rows_of_a_spec_run_as_the_whole_spec_would():
    path = REPO / "configs" / "sweep-controllers.toml"
    full = load_spec(path)
    rows = load_spec(path, ['only=["table-approach", "mlp"]'])
    assert [v.name for v in rows.variants] == ["table-approach", "mlp"]  # the spec's order
    want = {(t.variant, t.seed): t.config_toml for t in full.trials()}
    for t in rows.trials():  # the same trials, so one folder serves both
        assert want[(t.variant, t.seed)] == t.config_toml
        assert t.recording(Path("x")) == next(
            f for f in full.trials() if (f.variant, f.seed) == (t.variant, t.seed)).recording(Path("x"))
    for bad, says in (('only=["nope"]', "no variant 'nope'"), ("only=[]", "list of variant"),
                      ('only="table"', "list of variant")):
        with pytest.raises(ConfigError, match=says):
            load_spec(path, [bad])


# the tuning and ablation specs of the baselines (issue 21, items 3 and 4): the spec's
# kind, its default row, and how many values each setting takes over the variants
TUNING_SPECS = {"sweep-mlp.toml": ("mlp", "mlp", 3), "sweep-table.toml": ("table", "table", 2)}


@pytest.mark.parametrize("name", sorted(TUNING_SPECS))
def test_shipped_tuning_specs_vary_one_setting_at_a_time_around_the_default(name):
    kind, default_row, least = TUNING_SPECS[name]
    spec = load_spec(REPO / "configs" / name)
    assert len(spec.seeds) >= 5
    cfgs = {t.variant: config_from_toml(t.config_toml) for t in spec.trials()
            if t.seed == spec.seeds[0]}
    assert all(c.controller.kind == kind and c.record.frames == "none" for c in cfgs.values())
    default = load_config(None, [f"controller.kind={kind}"]).controller.settings
    assert cfgs[default_row].controller.settings == default
    values: dict[str, set] = {}
    for variant, c in cfgs.items():
        s = dataclasses.asdict(c.controller.settings)
        changed = {k for k, v in s.items() if v != getattr(default, k)}
        assert len(changed) <= 1 or variant == f"{kind}-old", (variant, changed)
        for k in changed:
            values.setdefault(k, {getattr(default, k)}).add(s[k])
    assert values and all(len(v) >= least for v in values.values()), values
