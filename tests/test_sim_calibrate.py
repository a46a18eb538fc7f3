"""`punctures sim calibrate`: fitted to the paper's Dataset 1 statistics only, inside the
documented physical ranges, reproducible, and refusing what it cannot do."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from recorder_helpers import run_cli

from punctures.apps import paper
from punctures.apps.calibration.chain import ChainResult, OcsvmSetting, pooled
from punctures.apps.calibration.fit import CalibrationFailed, first_points
from punctures.apps.calibration.objective import objective, profiled_setting, terms
from punctures.apps.calibration.space import (
    LOG_FLOOR,
    PHYSICAL,
    calibration_space,
    fittable,
    not_fitted,
)
from punctures.apps.calibration.targets import PAPER_DATASET1, Statistic, get_target
from punctures.errors import InvalidInput, PuncturesError
from punctures.recorder.sim.params import SimParams, Source, check_physical, param_ranges
from punctures.recorder.sim.profiles import load_profile

# The smallest real chain: one fitted magnitude, a campaign of 1-2 episodes per chamber
# and case, a tolerance that stops the search after one simplex step. On so few episodes
# the statistics are mostly noise, so whether a step lowers the objective depends on the
# seed's campaign: seed 2's start is not its best (seed 1's, since the internal channels,
# is, and such a fit ends "did not converge", which another test covers).
FIRST = calibration_space().keys[0]
TINY = ["--fit", FIRST, "--fraction", "0.05", "--tolerance", "1e9"]


def test_the_target_is_the_papers_dataset1_statistics_read_from_the_papers_numbers():
    target = get_target(PAPER_DATASET1)
    assert (target.plan, target.recipe) == ("paper-dataset1", "dataset1")
    numbers = target.paper_numbers()
    assert numbers["autoencoder accuracy"] == paper.AUTOENCODER_DATASET1.accuracy_pct / 100
    assert numbers["autoencoder error_ratio"] == pytest.approx(20.42 / 1.76)
    assert numbers["ocsvm precision"] == paper.OCSVM_DATASET1.precision == 1.0
    assert numbers["iforest accuracy"] == pytest.approx(0.8959)
    assert len(numbers) == 10  # three detectors x (accuracy, precision, recall) + the ratio


@pytest.mark.parametrize(
    "name", ["paper-dataset2", "paper-dataset3", "paper-severity", "dataset3", "severity"]
)
def test_a_target_naming_another_dataset_is_refused(name):
    with pytest.raises(InvalidInput, match="Dataset 1 statistics only"):
        get_target(name)


def test_the_optimisers_bounds_are_the_documented_physical_ranges():
    space = calibration_space()
    ranges = param_ranges()
    assert space.bounds() == [(0.0, 1.0)] * space.dimension
    for p in space.parameters:
        documented = ranges[p.key]
        assert p.range == documented
        assert p.from_unit(1.0) == pytest.approx(documented.high)
        assert p.from_unit(0.0) == pytest.approx(max(documented.low, LOG_FLOOR * documented.high))
        assert p.from_unit(-5.0) == p.from_unit(0.0) and p.from_unit(7.0) == p.from_unit(1.0)
    rng = np.random.default_rng(3)
    for u in (
        np.zeros(space.dimension),
        np.ones(space.dimension),
        rng.uniform(-1, 2, space.dimension),
    ):
        rig = check_physical(space.params_at(u))  # every point of the search is a physical rig
        for key, value in space.values(rig).items():
            assert ranges[key].contains(value), key
    start = space.params_at(space.start())
    assert start == SimParams()  # the fit starts at the uncalibrated rig, bit for bit


def test_every_parameter_is_fitted_or_left_out_for_a_stated_reason():
    fitted, left = set(fittable()), not_fitted()
    assert fitted | set(left) == set(param_ranges()) and not fitted & set(left)
    assert all(reason.strip() for reason in left.values())
    ranges = param_ranges()
    # the fitted physics: estimates, or documented ranges that state what the rig adds
    assert {k for k in fitted if ranges[k].source != Source.ESTIMATE} == {
        "mechanics.bending_stiffness_nm_per_rad",
        "imu_noise.accel_noise_ug_per_rthz",
        "imu_noise.gyro_noise_dps_per_rthz",
    }
    assert set(PHYSICAL) <= fitted and all(PHYSICAL[k] for k in PHYSICAL)
    for key in ("gas.gamma", "pneumatics.valve_orifice_mm", "mechanics.tip_mass_g"):
        assert "not an estimate" in left[key]  # datasheet and physics values stay
    assert "tip contact" in left["mechanics.contact_stiffness_n_per_m"]  # not in Dataset 1


def test_a_point_of_the_space_moves_only_its_own_parameters_inside_their_ranges():
    keys = ["mechanics.damping_s", "pneumatics.nominal_pressure_kpa", "variation.supply_std_kpa"]
    space = calibration_space(keys=keys)
    assert space.keys == tuple(keys)
    rig = space.params_at(np.array([1.0, 0.0, 0.5]))
    assert rig.mechanics.damping_s == pytest.approx(0.03)  # the top of its range
    assert rig.pneumatics.nominal_pressure_kpa == pytest.approx(5.0)  # the bottom of its range
    assert rig.variation.supply_std_kpa == pytest.approx(math.sqrt(8.0 * 8.0 * LOG_FLOOR))
    base = SimParams().to_dict()
    moved = rig.to_dict()
    for group, values in base.items():
        if isinstance(values, dict):
            for key, value in values.items():
                if f"{group}.{key}" not in keys:
                    assert moved[group][key] == value, f"{group}.{key}"
    with pytest.raises(ValueError, match="expected 3 coordinates"):
        space.params_at(np.zeros(2))


def test_the_first_design_is_the_start_and_one_trust_radius_along_each_coordinate():
    start = np.array([0.2, 0.9, 0.5])
    points = first_points(start, 0.25)
    assert len(points) == 4 and np.array_equal(points[0], start)
    for j, p in enumerate(points[1:]):
        assert np.allclose(p - start, 0.25 * np.eye(3)[j])


@pytest.mark.parametrize(
    ("key", "message"),
    [
        ("mechanics.gravity", "not fitted (documented (P"),
        ("variation.stiffness_cv", "rig-unit spread"),
        ("mechanics.contact_preload_mm", "no tip contact"),
        ("mechanics.stifness", "not a parameter of the simulated rig"),
        ("damping_s", "not a parameter of the simulated rig"),
    ],
)
def test_a_key_the_calibration_does_not_fit_is_refused_with_its_reason(key, message):
    with pytest.raises(InvalidInput, match=message.replace("(", r"\(")):
        calibration_space(keys=[key])


def test_the_objective_is_zero_at_the_papers_numbers_and_grows_away_from_them():
    target = get_target(PAPER_DATASET1)
    at_paper = ChainResult(target.paper_numbers(), 417, 212)
    assert objective(target, at_paper) == pytest.approx(0.0)
    worse = dict(target.paper_numbers(), **{"autoencoder error_ratio": 143.0})
    far = ChainResult(worse, 417, 212)
    z = {t.name: t.z for t in terms(target, far)}
    assert z["autoencoder error_ratio"] == pytest.approx(
        # the paper's one campaign and the candidate's: the same split size, both measured
        math.log(143 / (20.42 / 1.76)) / (math.sqrt(1 / 205 + 1 / 212) * math.sqrt(2))
    )
    assert objective(target, far) > 100
    assert all(s.statistic in Statistic for s in target.statistics)


def test_the_one_class_svms_unpublished_settings_are_profiled_out():
    """The one-class SVM's statistics count at the grid's setting closest to the paper's;
    the other detectors' terms are untouched, and without alternatives nothing changes."""
    target = get_target(PAPER_DATASET1)
    paper_numbers = target.paper_numbers()
    ocsvm = {k: v for k, v in paper_numbers.items() if k.startswith("ocsvm ")}
    trained = dict(paper_numbers, **{"ocsvm precision": 0.9, "ocsvm accuracy": 0.95})
    alone = ChainResult(trained, 417, 212)
    assert profiled_setting(target, alone) is None and objective(target, alone) > 100
    off = {k: v - 0.08 for k, v in ocsvm.items()}
    by_setting = {
        OcsvmSetting(0.01, 1.0): off,
        OcsvmSetting(0.02, 0.5): dict(ocsvm),
        OcsvmSetting(0.02, 1.0): {k: trained[k] for k in ocsvm},
        OcsvmSetting(0.05, 0.2): off,
    }
    profiled = ChainResult(trained, 417, 212, ocsvm_by_setting=by_setting)
    assert profiled_setting(target, profiled) == OcsvmSetting(0.02, 0.5)
    assert objective(target, profiled) == pytest.approx(0.0)
    assert [t.z for t in terms(target, profiled) if not t.name.startswith("ocsvm")] == [
        t.z for t in terms(target, alone) if not t.name.startswith("ocsvm")
    ]


def test_a_tiny_calibration_is_reproducible_and_writes_a_profile_with_provenance(tmp_path, capsys):
    outs = []
    # in this process, then on a local Dask cluster of two workers: the same profile
    for run, engine in (("a", []), ("b", ["--workers", "2"])):
        out = tmp_path / f"{run}.yaml"
        args = ["sim", "calibrate", "--target", PAPER_DATASET1, "--out", str(out), *engine]
        start = ["--start", "uncalibrated"]  # the defaults, as a named profile
        code, stdout, stderr = run_cli(
            [*args, "--seed", "2", "--budget", "6", *start, *TINY], capsys
        )
        assert code == 0, stderr
        assert (
            "evaluation 1/6: objective" in stderr
            and "autoencoder error ratio 1:" in stderr
            and f"wrote {out}" in stdout
        )
        outs.append(out)
    assert outs[0].read_bytes() == outs[1].read_bytes()  # same seed, same profile, any engine
    profile = load_profile(outs[0])
    assert profile.name == "paper-calibrated"
    prov = profile.provenance
    assert prov is not None and prov.seed == 2 and prov.code_version.startswith("softbot")
    assert prov.targets == get_target(PAPER_DATASET1).paper_numbers()
    assert "COBYLA" in prov.log and "evaluations: " in prov.log
    assert "objective (sum of squared z-scores): " in prov.log
    assert "campaigns per evaluation: 1 (seeds 2 to 2;" in prov.log
    assert "one-class SVM setting (profiled out" in prov.log and " x scale" in stderr
    sha = load_profile("uncalibrated").sha256
    assert f"started from: rig profile 'uncalibrated' (uncalibrated, sha256 {sha})" in prov.log
    group, field = FIRST.split(".")
    fitted, defaults = profile.params.to_dict(), SimParams().to_dict()
    assert fitted[group][field] != defaults[group][field]
    fitted[group][field] = defaults[group][field]
    assert fitted == defaults  # nothing but the fitted parameter moved


def test_campaigns_pool_into_one_result_of_their_means_and_summed_counts():
    target = get_target(PAPER_DATASET1)
    names = [s.name for s in target.statistics]
    ratio = next(s.name for s in target.statistics if s.statistic == Statistic.ERROR_RATIO)
    setting = OcsvmSetting(0.01, 0.5)

    def result(value: float, ratio_value: float, ocsvm: float) -> ChainResult:
        stats = {n: (ratio_value if n == ratio else value) for n in names}
        svm = {n: ocsvm for n in names if n.startswith("ocsvm")}
        return ChainResult(stats, 400, 200, (1.0, ratio_value), {setting: svm})

    a, b = result(0.90, 10.0, 0.5), result(0.98, 40.0, 0.7)
    assert pooled(target, [a]) is a
    both = pooled(target, [a, b])
    assert both.statistics[ratio] == pytest.approx(20.0)  # geometric: a ratio
    assert all(both.statistics[n] == pytest.approx(0.94) for n in names if n != ratio)
    assert (both.episodes, both.punctured, both.campaigns) == (800, 400, 2)
    assert both.mean_errors == pytest.approx((1.0, 25.0))
    assert both.ocsvm_by_setting[setting]["ocsvm accuracy"] == pytest.approx(0.6)
    assert objective(target, both) != objective(target, a)


def test_pooling_campaigns_never_makes_the_papers_numbers_more_certain_than_one_campaign():
    """C identical campaigns pooled: each difference's error falls from s sqrt(2) to
    s sqrt(1 + 1/C), never below the paper's own s, and by the same factor for every
    statistic, a published 1.0 included (with the counts summed alone, its binomial
    error would shrink as 1/n and its weight grow past the others')."""
    target = get_target(PAPER_DATASET1)
    off = {
        n: (v * 1.3 if n == "autoencoder error_ratio" else v - 0.02)
        for n, v in target.paper_numbers().items()
    }
    one = ChainResult(off, 413, 210)
    z1 = {t.name: t.z for t in terms(target, one)}
    for c in (2, 4, 20):
        many = pooled(target, [one] * c)
        assert many.campaigns == c and many.episodes == 413 * c
        zc = {t.name: t.z for t in terms(target, many)}
        gain = math.sqrt(2 / (1 + 1 / c))
        assert zc == pytest.approx({n: z * gain for n, z in z1.items()})
        assert objective(target, many) == pytest.approx(objective(target, one) * gain**2)
    assert z1["ocsvm precision"] == pytest.approx(
        -0.02 / (math.sqrt((212 / 214) * (2 / 214) / 214) * math.sqrt(2))
    )


def test_a_calibration_over_two_campaigns_runs_both_seeds(tmp_path, capsys):
    """Each evaluation pools the campaigns of seeds 2 and 3: its objective is neither
    seed's alone, and its history belongs to another fit than one campaign's."""
    args = ["sim", "calibrate", "--target", PAPER_DATASET1, *TINY, "--budget", "1"]

    def first_objective(seed: int, campaigns: int, history: Path) -> float:
        code, _, err = run_cli(
            [
                *args,
                "--seed",
                str(seed),
                "--campaigns",
                str(campaigns),
                "--history",
                str(history),
                "--out",
                str(tmp_path / "never.yaml"),
            ],
            capsys,
        )
        assert code == 1 and not (tmp_path / "never.yaml").exists(), err  # budget of 1
        return float(err.split("objective ")[1].split(" ")[0])

    two = first_objective(2, 2, tmp_path / "two.jsonl")
    assert two not in (
        first_objective(2, 1, tmp_path / "a.jsonl"),
        first_objective(3, 1, tmp_path / "b.jsonl"),
    )
    assert '"campaigns": 2' in (tmp_path / "two.jsonl").read_text().splitlines()[0]
    code, _, err = run_cli(
        [
            *args,
            "--seed",
            "2",
            "--history",
            str(tmp_path / "two.jsonl"),
            "--out",
            str(tmp_path / "x.yaml"),
        ],
        capsys,
    )
    assert code == 2 and "belongs to another fit" in err


def test_a_stopped_calibration_resumes_from_its_history(tmp_path, capsys):
    """A fit run again with its history replays the evaluations it holds (no chain run)
    and goes on to the same profile as an uninterrupted fit; another fit's history, or a
    damaged one, is refused."""
    history = tmp_path / "fit.jsonl"
    base = ["sim", "calibrate", "--target", PAPER_DATASET1, "--seed", "2", *TINY]
    whole = tmp_path / "whole.yaml"
    code, _, err = run_cli([*base, "--budget", "6", "--out", str(whole)], capsys)
    assert code == 0, err
    # stopped early (its budget ran out: nothing written), then resumed with more budget
    short = [*base, "--budget", "2", "--history", str(history), "--out", str(tmp_path / "x.yaml")]
    code, _, err = run_cli(short, capsys)
    assert code == 1 and not (tmp_path / "x.yaml").exists(), err
    assert len(history.read_text().splitlines()) == 3  # the fit's identity, two evaluations
    resumed = tmp_path / "resumed.yaml"
    code, _, err = run_cli(
        [*base, "--budget", "6", "--history", str(history), "--out", str(resumed)], capsys
    )
    assert code == 0, err
    assert err.count("(from the history)") == 2
    assert resumed.read_bytes() == whole.read_bytes()
    other = [*base[:-4], "--fit", FIRST, "--fraction", "0.05", "--tolerance", "1e9"]
    other[other.index("2")] = "3"  # another seed
    code, _, err = run_cli(
        [*other, "--budget", "2", "--history", str(history), "--out", str(tmp_path / "y.yaml")],
        capsys,
    )
    assert code == 2 and "belongs to another fit" in err and "seed" in err
    lines = history.read_text().splitlines()
    history.write_text("\n".join([lines[0], "{broken", *lines[1:]]) + "\n")
    code, _, err = run_cli(
        [*base, "--budget", "2", "--history", str(history), "--out", str(tmp_path / "z.yaml")],
        capsys,
    )
    assert code == 2 and "line 2 is damaged" in err


def test_a_calibration_that_cannot_converge_says_so_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "p.yaml"
    args = ["sim", "calibrate", "--target", PAPER_DATASET1, "--out", str(out), *TINY]
    code, stdout, stderr = run_cli([*args, "--budget", "1"], capsys)
    assert code == 1 and stdout == ""
    assert "did not converge: the budget of 1 evaluations ran out" in stderr
    assert "nothing was written" in stderr and not out.exists()
    assert issubclass(CalibrationFailed, PuncturesError) and CalibrationFailed.exit_code == 1


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--target", "paper-dataset2"], "Dataset 1 statistics only"),
        (["--target", "mystery"], "unknown target 'mystery'"),
        (["--target", PAPER_DATASET1, "--budget", "0"], "--budget"),
        (["--target", PAPER_DATASET1, "--fit", "variation.contact_preload_std_mm"], "no tip"),
        (["--target", PAPER_DATASET1, "--fit", "mechanics.gravity"], "not an estimate"),
        (["--target", PAPER_DATASET1, "--fit", "mechanics.nonsense"], "not a parameter"),
        (["--target", PAPER_DATASET1, "--seed", "-1"], "--seed"),
        (["--target", PAPER_DATASET1, "--campaigns", "0"], "--campaigns"),
        (["--target", PAPER_DATASET1, "--start", "no-such-rig"], "neither a built-in profile"),
        (["--target", PAPER_DATASET1, "--workers", "0"], "--workers"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, extra, message):
    out = tmp_path / "p.yaml"
    code, _, stderr = run_cli(["sim", "calibrate", "--out", str(out), *extra], capsys)
    assert code == 2
    assert message in stderr and stderr.count("\n") == 1
    assert not out.exists()


def test_an_existing_profile_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "p.yaml"
    out.write_text("mine\n")
    code, _, stderr = run_cli(
        ["sim", "calibrate", "--target", PAPER_DATASET1, "--out", str(out)], capsys
    )
    assert code == 2 and "already exists" in stderr
    assert out.read_text() == "mine\n"


def test_the_builtin_paper_calibrated_profile_is_a_paper_calibration_and_reproduces_default():
    from punctures.apps.report import CALIBRATION_METHOD
    from punctures.apps.reproduce import REPRODUCE_PROFILE

    assert REPRODUCE_PROFILE == "paper-calibrated"
    profile = load_profile("paper-calibrated")  # checked against every physical range
    prov = profile.provenance
    assert prov is not None and prov.method == CALIBRATION_METHOD
    assert prov.targets == pytest.approx(get_target(PAPER_DATASET1).paper_numbers())
    assert prov.seed is not None and "git " in prov.code_version
    assert "evaluations: " in prov.log and "objective (sum of squared z-scores)" in prov.log
    # only the fitted magnitudes differ from the uncalibrated rig
    fitted = set(fittable())
    ours, base = profile.params.to_dict(), SimParams().to_dict()
    for group, values in base.items():
        if isinstance(values, dict):
            for key, value in values.items():
                if f"{group}.{key}" not in fitted:
                    assert ours[group][key] == value, f"{group}.{key}"
