"""Every lesson of ``gimbal lesson`` end to end on the MuJoCo model (quick mode).

Each lesson's checks compare the library's numbers with the backend's measurement; here they
must all pass, be printed as computed, and a few are recomputed independently (the q vs −q
pose, 360° → −q and 720° → +q on the planner's continuous trajectory, the lecture's slips).
"""

from __future__ import annotations

import io
import math
import re
from pathlib import Path

import numpy as np
import pytest

from controller import quaternion as quat
from controller.cli import main
from controller.commands.lesson import print_result
from controller.lessons import LESSONS, LessonResult, get_lesson
from controller.lessons.lab import Lab
from controller.plots import read_log
from tests.helpers import geodesic_angle

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def assert_picture(path: Path) -> None:
    """A valid PNG with real content: signature, decodable, pixel std above a blank page's."""
    import matplotlib.image as mpimg

    assert path.is_file(), path
    assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and min(img.shape[:2]) > 100, img.shape
    assert float(img[..., :3].std()) > 0.03, f"{path} looks blank"


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, LessonResult]:
    """Every lesson run once (quick), shared by the tests below."""
    root = tmp_path_factory.mktemp("lessons")
    return {name: lesson.run(Lab(root / name, quick=True)) for name, lesson in LESSONS.items()}


def test_lessons_follow_the_lecture_order() -> None:
    assert list(LESSONS) == [
        "algebra",
        "euler-parameters",
        "complex-plane",
        "half-angle",
        "rotate-vector",
        "composition",
        "tangent-space",
        "double-cover",
        "exp-log",
        "deltas",
        "euler-angles",
        "slerp",
        "gimbal-lock",
    ]


@pytest.mark.parametrize("name", list(LESSONS))
def test_lesson_checks_pass_and_are_printed(results: dict[str, LessonResult], name: str) -> None:
    r = results[name]
    assert r.checks, f"{name} checks nothing"
    assert any(c.source == "backend" for c in r.checks), f"{name} measures nothing"
    bad = [c for c in r.checks if not c.ok]
    assert not bad, bad
    out = io.StringIO()
    print_result(r, out)
    text = out.getvalue()
    for c in r.checks:
        assert f"{c.expected:.4g}" in text and f"{c.got:.4g}" in text, c
    assert r.log is not None and r.log.is_file()


@pytest.mark.parametrize("name", list(LESSONS))
def test_lesson_pictures_are_valid_pngs(results: dict[str, LessonResult], name: str) -> None:
    assert results[name].pictures
    for p in results[name].pictures:
        assert_picture(p)


def test_double_cover_same_pose_for_q_and_minus_q(results: dict[str, LessonResult]) -> None:
    r = results["double-cover"]
    log = read_log(r.log)  # type: ignore[arg-type]
    achieved = np.stack([log[f"achieved_{c}"] for c in "wxyz"], axis=1)
    # Independently of the lesson: segment 1 is the hold at q, segment 2 the hold at −q (the
    # move to −q is no motion, so it has no segment); the sensor at the end of each.
    seg = log["segment"].astype(int)
    at_q, at_minus_q = achieved[seg == 1][-1], achieved[seg == 2][-1]
    q = quat.from_axis_angle([1, 1, 1], np.radians(120))
    assert math.degrees(float(geodesic_angle(at_q, at_minus_q))) < 0.5
    assert math.degrees(float(geodesic_angle(at_minus_q, -q))) < 0.5


def test_double_cover_360_is_minus_q_and_720_is_plus_q(results: dict[str, LessonResult]) -> None:
    r = results["double-cover"]
    assert r.values["w_after_360"] == pytest.approx(-1.0, abs=1e-9)
    assert r.values["w_after_720"] == pytest.approx(1.0, abs=1e-9)
    log = read_log(r.log)  # type: ignore[arg-type]
    # The measured roll joint really turned twice: 720° at the end (two encoder ticks of slack).
    assert abs(log["meas_2"][-1] - 720.0) < 0.5


def test_composition_orders_differ_by_the_predicted_angle(
    results: dict[str, LessonResult],
) -> None:
    r = results["composition"]
    qx, qy = quat.from_axis_angle([1, 0, 0], np.pi / 2), quat.from_axis_angle([0, 1, 0], np.pi / 2)
    predicted = math.degrees(float(geodesic_angle(quat.multiply(qy, qx), quat.multiply(qx, qy))))
    assert r.values["angle_deg"] == pytest.approx(predicted, abs=1e-9)
    assert abs(r.values["measured_angle_deg"] - predicted) < 0.5


def test_deltas_lecture_formula_misses_by_the_predicted_angle(
    results: dict[str, LessonResult],
) -> None:
    r = results["deltas"]
    q1 = quat.from_axis_angle([0, 0, 1], np.pi / 2)
    q2 = quat.multiply(q1, quat.from_axis_angle([1, 0, 0], np.pi / 3))
    wrong = quat.multiply(quat.exp(quat.log(quat.multiply(quat.conjugate(q1), q2))), q1)
    assert r.values["lecture_error_deg"] == pytest.approx(
        math.degrees(float(geodesic_angle(wrong, q2))), abs=1e-9
    )
    assert r.values["lecture_error_deg"] > 45


def test_euler_angles_lecture_entry_is_a_slip(results: dict[str, LessonResult]) -> None:
    assert results["euler-angles"].values["lecture_entry_error"] > 0.1


def test_euler_angles_names_the_lecture_order_in_both_conventions(
    results: dict[str, LessonResult],
) -> None:
    """The lecture's "XYZ order" is 'xyz' (a_x, a_y, a_z) or 'ZYX' (a_z, a_y, a_x) here; typing
    'XYZ' is another rotation, as far away as scipy says."""
    from scipy.spatial.transform import Rotation

    r = results["euler-angles"]
    text = "\n".join(r.lines)
    assert "'xyz' with (a_x, a_y, a_z) or 'ZYX' with (a_z, a_y, a_x)" in text
    away = Rotation.from_euler("xyz", [40, 20, 30], degrees=True).inv() * Rotation.from_euler(
        "XYZ", [40, 20, 30], degrees=True
    )
    assert r.values["xyz_vs_XYZ_deg"] == pytest.approx(np.degrees(away.magnitude()), abs=1e-9)
    assert 25 < r.values["xyz_vs_XYZ_deg"] < 27  # the 26° the issue measured
    assert f"{r.values['xyz_vs_XYZ_deg']:.1f}° away" in text


def test_slerp_is_the_only_constant_rate_path(results: dict[str, LessonResult]) -> None:
    v = results["slerp"].values
    assert v["SLERP_rate_spread"] < 1e-6
    for other in ("Euler XYZ", "joints", "NLERP"):
        assert v[f"{other}_rate_spread"] > 0.05, other
    assert v["NLERP_measured_ratio_range"] > 5 * v["SLERP_measured_ratio_range"]


def test_gimbal_lock_slows_the_planner_down(results: dict[str, LessonResult]) -> None:
    v = results["gimbal-lock"].values
    assert v["duration_60"] < v["duration_80"] < v["duration_88"]
    assert v["needed_joint_speed_88"] > 10 * 120  # far beyond any servo


def test_cli_lesson_lists_every_lesson(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["lesson"]) == 0
    out = capsys.readouterr().out
    for name in LESSONS:
        assert name in out


def test_cli_lesson_runs_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["lesson", "rotate-vector", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "q p₁ q⁻¹" in out and "measured payload nose x" in out
    assert_picture(tmp_path / "rotate-vector.png")


def test_cli_unknown_lesson_is_one_line_listing_the_lessons(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["lesson", "quaternions"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "'quaternions'" in err[0] and "slerp" in err[0] and "gimbal-lock" in err[0]


def test_get_lesson_unknown_raises_config_error() -> None:
    with pytest.raises(ValueError, match=r"expected one of algebra, .*got 'nope'"):
        get_lesson("nope")


def test_a_lesson_by_its_number_in_the_list() -> None:
    names = list(LESSONS)
    assert [get_lesson(str(i)).name for i in range(1, len(names) + 1)] == names
    with pytest.raises(ValueError, match=rf"expected a number 1 to {len(names)} or a name"):
        get_lesson(str(len(names) + 1))


def test_a_mistyped_lesson_name_gets_the_closest_one() -> None:
    with pytest.raises(ValueError, match=r"did you mean 'double-cover'\?"):
        get_lesson("doble-cover")
    with pytest.raises(ValueError) as info:
        get_lesson("xyzzy")
    assert "did you mean" not in str(info.value)


def test_half_angle_gives_the_lectures_reason_and_names_the_move_it_made(
    results: dict[str, LessonResult],
) -> None:
    r = results["half-angle"]
    text = "\n".join(r.lines)
    assert "q v∥ q⁻¹ = v∥, q v⊥ q⁻¹ = q² v⊥" in text
    labels = [c.label for c in r.checks]
    assert "payload z after q = e^{(π/4)j} (90° about y): angle to i" in labels
    assert not any("after e^{(π/2)j}" in label for label in labels)  # it moved by e^{(π/4)j}
    (reason,) = [c for c in r.checks if c.label.startswith("q v⊥ q⁻¹ vs q² v⊥")]
    assert reason.ok


def test_tangent_space_shows_one_identity_once(results: dict[str, LessonResult]) -> None:
    """w(q⁻¹q̇) and q·q̇ are one number; the lesson no longer checks it twice as if two."""
    r = results["tangent-space"]
    labels = [c.label for c in r.checks]
    assert not any(label.startswith("max |w(q⁻¹q̇)|") for label in labels)
    assert "w(q*q̇) − q·q̇, the identity (max)" in labels
    assert "one identity, not a second confirmation" in "\n".join(r.lines)


def test_equal_scales_makes_a_cube_around_the_points() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from controller.lessons.pictures import equal_scales

    ax = plt.figure().add_subplot(projection="3d")
    points = np.array([[0.0, 0.0, 0.0], [60.0, 0.0, 5.0], [30.0, 2.0, 1.0]])
    equal_scales(ax, points)
    spans = [np.diff(lim)[0] for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    assert spans == pytest.approx([spans[0]] * 3)
    assert spans[0] >= 60.0
    for lim, column in zip((ax.get_xlim(), ax.get_ylim(), ax.get_zlim()), points.T, strict=True):
        assert lim[0] <= column.min() and column.max() <= lim[1]
    plt.close(ax.figure)


def test_slerp_lesson_says_what_its_numbers_show(results: dict[str, LessonResult]) -> None:
    """NLERP turns no further than SLERP (the same great circle); the planned |ω|/(L ṡ) shows
    SLERP's constant speed (the single-tick measured ranges overlapped for all four); no
    "fitted lag 0 ms"; the Euler path names its convention."""
    r = results["slerp"]
    text = "\n".join(r.lines)
    lo, hi = r.values["SLERP_plan_ratio"]
    assert lo == pytest.approx(1.0, abs=1e-6) and hi == pytest.approx(1.0, abs=1e-6)
    for other in ("Euler XYZ", "joints", "NLERP"):
        lo, hi = r.values[f"{other}_plan_ratio"]
        assert hi - lo > 0.05, other
    assert "NLERP follows the same great circle (151.82°)" in text
    assert "the others speed up and slow down and go further" not in text
    assert "fitted lag" not in text and "lag 0 ms" not in text
    assert "'XYZ') (upper case, scipy's rule: intrinsic" in text


@pytest.mark.parametrize(
    "lesson, slip",
    [
        ("composition", "it is p₂, the vector turned twice, not q₂"),
        ("exp-log", "log(e^{n̂θ}) = n̂θ holds for θ <= π only"),
        ("algebra", "here q₂ q₁ is the product, q₁·q₂ = w₁w₂ + v₁·v₂ the dot product"),
        ("slerp", "the t is missing, (1−t)p(0) + t p(1)"),
    ],
)
def test_the_lectures_slips_are_pointed_out_where_their_topic_is_taught(
    results: dict[str, LessonResult], lesson: str, slip: str
) -> None:
    assert slip in "\n".join(results[lesson].lines)


def test_the_exp_log_slip_shows_the_other_way_round(results: dict[str, LessonResult]) -> None:
    line = next(x for x in results["exp-log"].lines if "log(e^{n̂·200°}) = " in x)
    shown = [float(v) for v in re.findall(r"[-+]\d+\.\d", line.split("200°}) = ")[1])[:3]]
    n = np.array([0.0, 1.0, 1.0]) / np.sqrt(2)
    np.testing.assert_allclose(shown, -160 * n, atol=0.06)  # 160° about −n̂, to the digit shown


def test_double_cover_plans_a_quaternion_continuous_on_s3(results: dict[str, LessonResult]) -> None:
    """Its picture labels the planned w "continuous on S³": no jump from −1 to +1 at an absolute
    waypoint (the plan takes each target's sign from where it is)."""
    from controller.plots import read_log

    log = read_log(results["double-cover"].log)
    plan = np.stack([log[f"plan_{c}"] for c in "wxyz"], axis=1)
    step = np.abs(np.diff(plan, axis=0)).max()
    assert step < 0.05, f"the planned quaternion jumps by {step:.3f} in one tick"
    assert plan[:, 0].min() < -0.99  # and it does reach −1 (a full turn) on the way
