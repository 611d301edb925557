"""
profiles.py: the project's profile file loads, evaluates like an independent
interpolator (scipy), lists its change times, and every bad file is refused
with an error naming the key.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.interpolate import interp1d

from microflu_mpc.profiles import (Profile, ProfileError, load_profile, load_profiles,
                                   profile_from_dict)

CONFIG = Path(__file__).resolve().parents[4] / "config"
PROFILES = CONFIG / "profiles.yaml"
NAMES = ("different_steps", "equal_steps", "triangle")


def _oracle(profile: Profile, t: np.ndarray) -> np.ndarray:
    kind = "previous" if profile.kind == "steps" else "linear"
    cols = []
    for bp in profile.breakpoints:
        f = interp1d(bp[:, 0], bp[:, 1], kind=kind, bounds_error=False,
                     fill_value=(bp[0, 1], bp[-1, 1]))
        cols.append(f(t))
    return np.column_stack(cols)


def test_the_project_file_has_the_papers_three_profiles():
    profiles = load_profiles(PROFILES, n_lines=3)
    assert set(profiles) == set(NAMES)
    assert profiles["triangle"].pressure_max_pa == 60000.0
    assert profiles["different_steps"].pressure_max_pa is None
    assert profiles["triangle"].kind == "ramp"


@pytest.mark.parametrize("name", NAMES)
def test_evaluation_matches_scipy(name):
    profile = load_profile(PROFILES, name)
    rng = np.random.default_rng(4)
    t = np.concatenate([rng.uniform(-1.0, profile.duration_s + 5.0, 500),
                        np.concatenate([bp[:, 0] for bp in profile.breakpoints])])
    np.testing.assert_allclose(profile.setpoints_ul_s(t), _oracle(profile, t), rtol=1e-12)
    # a scalar time gives one value per line
    s = profile.setpoints_ul_s(float(t[0]))
    assert s.shape == (profile.n_lines,)
    np.testing.assert_allclose(s, _oracle(profile, t[:1])[0], rtol=1e-12)
    # one float time (the player's fast path) gives the array's numbers to the bit
    np.testing.assert_array_equal(np.array([profile.setpoints_ul_s(float(x)) for x in t]),
                                  profile.setpoints_ul_s(t))


def test_steps_hold_from_their_time():
    p = load_profile(PROFILES, "different_steps")
    np.testing.assert_array_equal(p.setpoints_ul_s(0.0), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(p.setpoints_ul_s(9.999), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(p.setpoints_ul_s(10.0), [3.0, 1.0, 2.0])
    np.testing.assert_array_equal(p.setpoints_ul_s(25.0), [2.0, 3.0, 1.0])
    np.testing.assert_array_equal(p.change_times(), [0.0, 10.0, 20.0])
    np.testing.assert_array_equal(p.update_times(0.1), [0.0, 10.0, 20.0])


def test_ramp_interpolates_and_updates_every_period():
    p = load_profile(PROFILES, "triangle")
    np.testing.assert_allclose(p.setpoints_ul_s(5.0), [3.0, 3.0, 3.0])
    np.testing.assert_allclose(p.setpoints_ul_s(30.0), [6.0, 6.0, 6.0])
    np.testing.assert_array_equal(p.change_times(), [0.0, 20.0, 40.0])
    times = p.update_times(0.1)
    assert len(times) == 401
    np.testing.assert_allclose(np.diff(times), 0.1, atol=1e-9)
    assert times[0] == 0.0 and times[-1] == pytest.approx(40.0)


def test_ramp_update_times_keep_the_corners():
    p = profile_from_dict("r", {"kind": "ramp", "duration": 1.0,
                                "lines": [[[0.0, 0.0], [0.25, 1.0], [1.0, 0.0]]]})
    times = p.update_times(0.1)
    assert 0.25 in times.tolist()
    assert np.all(np.diff(times) > 0)


def test_a_step_to_the_same_value_is_not_a_change():
    p = profile_from_dict("s", {"kind": "steps", "duration": 3.0,
                                "lines": [[[0.0, 1.0], [1.0, 1.0], [2.0, 2.0]],
                                          [[0.0, 5.0]]]})
    np.testing.assert_array_equal(p.change_times(), [0.0, 2.0])


GOOD = {"kind": "steps", "duration": 10.0, "lines": [[[0.0, 1.0], [5.0, 2.0]]]}


@pytest.mark.parametrize("change, match", [
    ({"kind": "stair"}, r"'p\.kind' must be one of \['steps', 'ramp'\]"),
    ({"duration": -1.0}, r"'p\.duration' must be > 0"),
    ({"duration": "10"}, r"'p\.duration' must be a number"),
    ({"duration": 4.0}, r"'p\.lines\[0\]\[1\]\[0\]': time 5\.0 s is after .* duration 4\.0"),
    ({"pressure_max": 0.0}, r"'p\.pressure_max' must be > 0 Pa"),
    ({"pressure_max": "6e4"}, r"'p\.pressure_max' must be a number .*signed exponent"),
    ({"lines": []}, r"'p\.lines' must be a non-empty list"),
    ({"lines": [[[1.0, 1.0]]]}, r"'p\.lines\[0\]\[0\]\[0\]': the first breakpoint must be "
                                r"at time 0\.0"),
    ({"lines": [[[0.0, 1.0], [0.0, 2.0]]]}, r"'p\.lines\[0\]\[1\]\[0\]': breakpoint times "
                                            r"must increase strictly"),
    ({"lines": [[[0.0, -1.0]]]}, r"'p\.lines\[0\]\[0\]\[1\]' is a flow setpoint and must "
                                 r"be >= 0"),
    ({"lines": [[[0.0, float("nan")]]]}, r"'p\.lines\[0\]\[0\]\[1\]' must be finite"),
    ({"lines": [[[0.0, 1.0, 2.0]]]}, r"'p\.lines\[0\]\[0\]' must be a pair"),
    ({"lines": [[]]}, r"'p\.lines\[0\]' must be a non-empty list"),
    ({"pressure_maxx": 1.0}, r"'p' has unknown key\(s\) \['pressure_maxx'\]"),
])
def test_bad_profiles_name_the_key(change, match):
    data = dict(GOOD, **change)
    with pytest.raises(ProfileError, match=match):
        profile_from_dict("p", data)


@pytest.mark.parametrize("missing", ["kind", "duration", "lines"])
def test_missing_keys_are_named(missing):
    data = {k: v for k, v in GOOD.items() if k != missing}
    with pytest.raises(ProfileError, match=rf"missing key 'p\.{missing}'"):
        profile_from_dict("p", data)


def test_line_count_must_match_the_bench():
    with pytest.raises(ProfileError, match=r"'different_steps\.lines' has 3 entries but the "
                                           r"bench has 2 lines"):
        load_profile(PROFILES, "triangle", n_lines=2)


def test_file_errors(tmp_path):
    with pytest.raises(ProfileError, match="cannot read profile file"):
        load_profiles(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ProfileError, match="is not valid YAML"):
        load_profiles(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ProfileError, match="must be a non-empty mapping"):
        load_profiles(bad)
    with pytest.raises(ProfileError, match=r"no profile named 'nope'; the file has "
                                           r"\['different_steps', 'equal_steps', 'triangle'\]"):
        load_profile(PROFILES, "nope")


def test_an_error_in_any_profile_names_the_file_and_the_profile(tmp_path):
    data = yaml.safe_load(PROFILES.read_text())
    data["different_steps"]["lines"][1][2][1] = -3.0
    path = tmp_path / "profiles.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ProfileError, match=rf"{path}: 'different_steps\.lines\[1\]\[2\]\[1\]'"):
        load_profile(path, "triangle")


def test_bad_evaluation_times():
    p = load_profile(PROFILES, "triangle")
    with pytest.raises(ValueError, match="must be finite"):
        p.setpoints_ul_s(float("inf"))
    with pytest.raises(ValueError, match="1-D array"):
        p.setpoints_ul_s(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="period_s must be a finite number > 0"):
        p.update_times(0.0)
