"""
The runner's Fast DDS discovery profile: written and pointed at, or left
to the user's own choice.
"""

import xml.etree.ElementTree as ET

from microflu_experiments.dds_profile import (PROFILE, PROFILE_VARIABLES, discovery_env,
                                              main, without_ours)

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_profile_is_written_and_named_in_the_environment(tmp_path):
    env = {}
    said = discovery_env(tmp_path / "results", env)
    path = tmp_path / "results" / "fastdds_discovery.xml"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(path)
    assert "fast discovery" in said and str(path) in said
    root = ET.parse(path).getroot()
    part = root.find("f:participant", NS)
    assert part.get("is_default_profile") == "true"
    disc = part.find("f:rtps/f:builtin/f:discovery_config", NS)
    period = disc.find("f:leaseAnnouncement", NS)
    assert float(period.find("f:sec", NS).text) + 1e-9 * float(
        period.find("f:nanosec", NS).text) < 1.0            # faster than the 3 s default
    lease = float(disc.find("f:leaseDuration/f:sec", NS).text)
    assert lease < 20.0                                       # below the runner's gone timeout
    assert int(disc.find("f:initialAnnouncements/f:count", NS).text) >= 5


def test_a_profile_of_the_user_or_another_rmw_is_left_alone(tmp_path):
    for var in PROFILE_VARIABLES:
        env = {var: "/my/profile.xml"}
        assert "yours" in discovery_env(tmp_path, env)
        assert env == {var: "/my/profile.xml"}
    env = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert "rmw_cyclonedds_cpp" in discovery_env(tmp_path, env)
    assert env == {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert not (tmp_path / "fastdds_discovery.xml").exists()


def test_the_scripts_profile_is_written_by_main_and_taken_back_by_without_ours(tmp_path):
    path = tmp_path / "install" / "microflu_fastdds_discovery.xml"
    assert main([str(path)]) == 0 and path.read_text() == PROFILE
    env = {"FASTRTPS_DEFAULT_PROFILES_FILE": str(path)}
    said = discovery_env(tmp_path / "results", env)      # the runner replaces it by its own
    assert "fast discovery" in said and env["FASTRTPS_DEFAULT_PROFILES_FILE"] != str(path)
    without_ours(env)
    assert env == {}                                      # Fast DDS's default timing
    mine = {"FASTDDS_DEFAULT_PROFILES_FILE": "/my/profile.xml"}
    without_ours(mine)
    assert mine == {"FASTDDS_DEFAULT_PROFILES_FILE": "/my/profile.xml"}


def test_main_wants_one_path(capsys):
    assert main([]) == 2
    assert "usage: python -m microflu_experiments.dds_profile PATH" in capsys.readouterr().err
