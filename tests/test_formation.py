"""Formation offsets with quintic transitions (eqs. 1-3), the paper's schedule, load-time checks."""

from __future__ import annotations

import numpy as np
import pytest

from robot_agent.config.formation_file import BUILTIN_FORMATIONS, read_formation_file
from robot_agent.config.toml_reader import ConfigError
from robot_agent.geometry import Formation, FormationError, SafetyLimits
from robot_agent.geometry.formation import ScheduleEntry, Shape


def offsets(formation: Formation, follower: int, s: float) -> tuple[float, float]:
    o = formation.offset(follower, s)
    return float(o.p), float(o.q)


def test_paper_shapes_and_schedule(paper):
    assert paper.followers == [1, 2]
    for s in (0.0, 3.0, 6.2):
        assert offsets(paper, 1, s) == pytest.approx((-0.7, 0.5))
        assert offsets(paper, 2, s) == pytest.approx((-0.7, -0.5))
    for s in (9.2, 11.0, 12.7):
        assert offsets(paper, 1, s) == pytest.approx((-0.7, 0.0))
        assert offsets(paper, 2, s) == pytest.approx((-1.4, 0.0))
    for s in (15.8, 20.0, 100.0):
        assert offsets(paper, 1, s) == pytest.approx((-0.7, 0.5))
        assert offsets(paper, 2, s) == pytest.approx((-0.7, -0.5))
    assert paper.schedule_end == 15.8


def test_f2_drops_back_first_then_both_close_in(paper):
    assert offsets(paper, 2, 7.7) == pytest.approx((-1.4, -0.5))  # dropped back, still wide
    assert offsets(paper, 1, 7.7) == pytest.approx((-0.7, 0.5))
    p2, q2 = offsets(paper, 2, 8.45)
    assert p2 == pytest.approx(-1.4) and q2 == pytest.approx(-0.25)  # quintic midpoint
    # On the way back both open out first, then F2 moves up.
    assert offsets(paper, 2, 14.25) == pytest.approx((-1.4, -0.5))
    assert offsets(paper, 1, 14.25) == pytest.approx((-0.7, 0.5))


def test_eq3_quintic_values(paper):
    # Inside 7.7-9.2, q1 = 0.5 + (0 - 0.5)(6 sd^5 - 15 sd^4 + 10 sd^3).
    for sd in (0.1, 0.25, 0.5, 0.9):
        s = 7.7 + sd * 1.5
        expected = 0.5 - 0.5 * (6 * sd**5 - 15 * sd**4 + 10 * sd**3)
        assert float(paper.offset(1, s).q) == pytest.approx(expected, abs=1e-12)


def test_value_first_and_second_derivative_continuous_at_every_transition_end(paper):
    ends = [6.2, 7.7, 9.2, 12.7, 14.25, 15.8]
    eps = 1e-9
    for follower in paper.followers:
        for s in ends:
            before, after = paper.offset(follower, s - eps), paper.offset(follower, s + eps)
            for name in ("p", "dp", "ddp", "q", "dq", "ddq"):
                assert float(getattr(before, name)) == pytest.approx(float(getattr(after, name)), abs=1e-6), (
                    follower,
                    s,
                    name,
                )


def test_derivatives_agree_with_finite_differences(paper):
    s = np.linspace(0.0, 20.0, 20001)
    h = 1e-6
    for follower in paper.followers:
        mid, plus, minus = (paper.offset(follower, s + d) for d in (0.0, h, -h))
        for value, first, second in (("p", "dp", "ddp"), ("q", "dq", "ddq")):
            fd1 = (getattr(plus, value) - getattr(minus, value)) / (2 * h)
            fd2 = (getattr(plus, first) - getattr(minus, first)) / (2 * h)
            np.testing.assert_allclose(fd1, getattr(mid, first), atol=1e-6)
            np.testing.assert_allclose(fd2, getattr(mid, second), atol=1e-5)


@pytest.mark.parametrize("name", sorted(BUILTIN_FORMATIONS))
def test_the_offsets_do_not_depend_on_which_arc_lengths_are_asked_together(name):
    # The control loop asks for a horizon of 21 arc lengths, which skips the ramps it does not
    # meet: the numbers must be those of every arc length asked alone and of all of them at
    # once (to the last bits that numpy's vector and scalar arithmetic differ by).
    formation = read_formation_file(BUILTIN_FORMATIONS[name])
    s = np.linspace(-1.0, formation.schedule_end + 2.0, 4001)
    for follower in formation.followers:
        together = formation.offset(follower, s)
        alone = [formation.offset(follower, float(value)) for value in s[::50]]
        horizons = [formation.offset(follower, s[i : i + 21]) for i in range(0, s.size - 21, 21)]
        for key in ("p", "dp", "ddp", "q", "dq", "ddq"):
            every = getattr(together, key)
            single = np.array([getattr(one, key) for one in alone])
            np.testing.assert_allclose(single, every[::50], rtol=0.0, atol=1e-12, err_msg=f"{follower} {key}")
            pieces = np.concatenate([getattr(piece, key) for piece in horizons])
            np.testing.assert_allclose(pieces, every[: pieces.size], rtol=0.0, atol=1e-12, err_msg=f"{follower} {key}")


def test_paper_passes_its_checks_on_the_lemniscate(paper, lemniscate):
    paper.check(lemniscate, SafetyLimits())


def test_packaged_file_is_the_paper_formation(paper):
    loaded = read_formation_file(BUILTIN_FORMATIONS["paper"])
    s = np.linspace(0.0, 20.0, 401)
    for follower in (1, 2):
        a, b = loaded.offset(follower, s), paper.offset(follower, s)
        np.testing.assert_array_equal(a.p, b.p)
        np.testing.assert_array_equal(a.q, b.q)
    assert loaded.version == 1 and loaded.name == "paper"


def formation_file(tmp_path, shapes: str, schedule: str, header: str = 'name = "test"\n'):
    file = tmp_path / "formation.toml"
    file.write_text(header + shapes + schedule)
    return file


WIDE = "[shapes.wide]\n1 = [-0.7, 0.7]\n2 = [-0.7, -0.7]\n"
TRIANGLE = "[shapes.triangle]\n1 = [-0.7, 0.5]\n2 = [-0.7, -0.5]\n"
START = '[[schedule]]\nshape = "triangle"\n'


def test_offset_near_the_radius_of_curvature_is_rejected(tmp_path, lemniscate):
    file = formation_file(tmp_path, WIDE, '[[schedule]]\nshape = "wide"\n')
    with pytest.raises(ConfigError) as info:
        read_formation_file(file, lemniscate)
    message = str(info.value)
    assert str(file) in message and "follower 1" in message and "s_c =" in message
    assert "radius of curvature" in message


def test_collision_with_the_leader_is_rejected(tmp_path, lemniscate):
    shapes = TRIANGLE + "[shapes.tight]\n1 = [-0.4, 0.0]\n2 = [-1.2, 0.0]\n"
    file = formation_file(tmp_path, shapes, START + '[[schedule]]\nshape = "tight"\nwindow = [2.0, 4.0]\n')
    with pytest.raises(ConfigError) as info:
        read_formation_file(file, lemniscate)
    message = str(info.value)
    assert "the leader and follower 1" in message and "s_c =" in message


def test_followers_crossing_each_other_are_rejected(lemniscate):
    """Swapping sides in one go makes F1 and F2 meet in the middle."""
    formation = Formation(
        "swap",
        {
            "triangle": Shape("triangle", {1: (-0.7, 0.5), 2: (-0.7, -0.5)}),
            "swapped": Shape("swapped", {1: (-0.7, -0.5), 2: (-0.7, 0.5)}),
        },
        [ScheduleEntry("triangle"), ScheduleEntry("swapped", (3.0, 5.0))],
    )
    with pytest.raises(FormationError, match="follower 1 and follower 2 come"):
        formation.check(lemniscate)


def test_too_steep_p_transition_is_rejected(tmp_path, lemniscate):
    shapes = TRIANGLE + "[shapes.back]\n1 = [-0.7, 0.5]\n2 = [-2.7, -0.5]\n"
    file = formation_file(tmp_path, shapes, START + '[[schedule]]\nshape = "back"\nwindow = [2.0, 3.0]\n')
    with pytest.raises(ConfigError, match="p changes too fast"):
        read_formation_file(file, lemniscate)


@pytest.mark.parametrize(
    "shapes, schedule, key, message",
    [
        (TRIANGLE, '[[schedule]]\nshape = "column"\n', "schedule[0].shape", "unknown shape"),
        (
            TRIANGLE,
            START + '[[schedule]]\nshape = "triangle"\nwindow = [9.0, 6.0]\n',
            "schedule[1].window",
            "must increase",
        ),
        (
            TRIANGLE,
            START + '[[schedule]]\nshape = "triangle"\nwindow = [nan, 6.0]\n',
            "schedule[1].window[0]",
            "finite",
        ),
        (TRIANGLE, START + '[[schedule]]\nshape = "triangle"\n', "schedule[1].window", "missing"),
        (
            TRIANGLE,
            START + '[[schedule]]\nshape = "triangle"\nwindow = [1.0, "x"]\n',
            "schedule[1].window[1]",
            "number",
        ),
        (
            TRIANGLE,
            START + '[[schedule]]\nshape = "triangle"\nwindow = [1, 2]\nwindows = { "3.p" = [1, 2] }\n',
            None,
            "unknown follower",
        ),
        (
            TRIANGLE,
            START + '[[schedule]]\nshape = "triangle"\nwindow = [1, 2]\nwindows = { "1.z" = [1, 2] }\n',
            "schedule[1].windows.1.z",
            "expected a key",
        ),
        (
            TRIANGLE,
            START + '[[schedule]]\nshape = "triangle"\nwindow = [1, 2]\nwindows = { "1.p" = [0, 2] }\n',
            "schedule[1].windows.1.p",
            "inside",
        ),
        (TRIANGLE, START + '[[schedule]]\nshape = "triangle"\nwindw = [1, 2]\n', "schedule[1].windw", "unknown key"),
        (TRIANGLE, START + '[[schedule]]\nshape = "triangle"\n', "schedule[1].window", "missing"),
        (TRIANGLE, '[[schedule]]\nshape = "triangle"\nwindow = [0, 1]\n', "schedule[0].window", "no window"),
        ("[shapes.triangle]\n1 = [-0.7]\n", START, "shapes.triangle.1", "expected 2 values, got 1"),
        ("[shapes.triangle]\nF1 = [-0.7, 0.5]\n", START, "shapes.triangle.F1", "positive integers"),
        (TRIANGLE + "[shapes.other]\n1 = [-0.7, 0.5]\n", START, None, "has followers [1]"),
        (TRIANGLE, "", "schedule", "missing"),
        ("", START, "shapes", "missing"),
    ],
)
def test_bad_formation_files_name_file_and_key(tmp_path, shapes, schedule, key, message):
    file = formation_file(tmp_path, shapes, schedule)
    with pytest.raises(ConfigError) as info:
        read_formation_file(file)
    text = str(info.value)
    assert text.startswith(str(file)) and "\n" not in text
    if key is not None:
        assert info.value.key == key, text
    assert message in text


def test_overlapping_transitions_are_rejected(tmp_path):
    shapes = TRIANGLE + "[shapes.column]\n1 = [-0.7, 0.0]\n2 = [-1.4, 0.0]\n"
    schedule = (
        START
        + '[[schedule]]\nshape = "column"\nwindow = [6.2, 9.2]\n'
        + '[[schedule]]\nshape = "triangle"\nwindow = [9.0, 12.0]\n'
    )
    with pytest.raises(ConfigError, match=r"schedule\[2\]: window starts at 9.0 m, inside the previous"):
        read_formation_file(formation_file(tmp_path, shapes, schedule))


def test_unknown_follower_is_a_clear_error(paper):
    with pytest.raises(FormationError, match="no follower 3"):
        paper.offset(3, 0.0)
