"""Configuration: defaults that work, unknown keys refused, one-line errors, exit 78."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from daemon.config import Config, ConfigError, load_config, parse_config, to_toml

ROOT = Path(__file__).resolve().parents[2]


class TestDecode:
    def test_no_file_is_the_embedded_default(self) -> None:
        """Without a file the daemon runs the simulated lidar on a loopback-only peer."""
        config = load_config(None)
        assert config.lidar.model == "sim"
        assert config.zenoh.mode == "peer"
        assert config.zenoh.listen == ["tcp/127.0.0.1:7447"]
        assert config.zenoh.encoding == "json"

    def test_odometry_noise_defaults_are_the_estimators(self) -> None:
        """The config writes OdometryNoise's defaults out (it loads no numpy): they agree."""
        import dataclasses

        from estimator.odometry import OdometryNoise

        odometry = load_config(None).odometry
        for field in dataclasses.fields(OdometryNoise):
            assert getattr(odometry, field.name) == getattr(OdometryNoise(), field.name)

    def test_default_baud_is_the_models_own(self) -> None:
        """Changing only the model gives that model's line rate (an LD06 streams at 230400)."""
        from daemon.device import line_baud

        assert line_baud(parse_config('[lidar]\nmodel = "ld06"\n').lidar) == 230400
        assert line_baud(parse_config('[lidar]\nmodel = "rplidar"\n').lidar) == 115200
        lidar = parse_config('[lidar]\nmodel = "ld06"\nbaud = 115200\n').lidar
        assert line_baud(lidar) == 115200

    def test_the_design_example_decodes(self) -> None:
        """The configuration block of DESIGN.md is accepted as written."""
        text = """
[robot]
id = "z250-01"
[lidar]
model = "rplidar"
port = "/dev/lidar"
baud = 115200
mount = { x = 0.1, y = 0.0, yaw = 3.14159 }
[estimator]
mode = "paper"
[zenoh]
mode = "client"
listen = []
connect = ["tcp/127.0.0.1:7447"]
config_file = ""
[log]
level = "debug"
"""
        config = parse_config(text)
        assert config.lidar.mount.yaw == pytest.approx(3.14159)
        assert config.estimator.mode == "paper"
        assert config.zenoh.connect == ["tcp/127.0.0.1:7447"]

    def test_printed_config_reads_back_equal(self) -> None:
        """--print-config output is a TOML file that decodes to the same configuration."""
        config = parse_config('[robot]\nid = "r-7"\n[zenoh]\nencoding = "msgpack"\n')
        assert parse_config(to_toml(config)) == config
        assert parse_config(to_toml(Config())) == Config()

    def test_relative_zenoh_file_is_relative_to_the_toml(self, tmp_path: Path) -> None:
        """zenoh.config_file may be relative; it is resolved against the TOML file's folder."""
        path = tmp_path / "robot.toml"
        path.write_text('[zenoh]\nconfig_file = "zenoh/client.json5"\n')
        assert load_config(path).zenoh.config_file == str(tmp_path / "zenoh" / "client.json5")

    @pytest.mark.parametrize(
        ("text", "why"),
        [
            ("[lidar]\nmodle = 'rplidar'\n", "unknown field `modle`"),
            ("[lidr]\n", "unknown field `lidr`"),
            ("[robot]\nid = 'a/b'\n", "robot id"),
            ("[robot]\nid = '*'\n", "robot id"),
            ("[lidar]\nbaud = 'fast'\n", "Expected `int`"),
            ("[lidar]\nmodel = 'velodyne'\n", "velodyne"),
            ("[lidar.mount]\nx = nan\n", "finite"),
            ("[daemon]\nbackoff_min_s = 0\n", "> 0.0"),
            ("[daemon]\nbackoff_min_s = 3\nbackoff_max_s = 1\n", "backoff_max_s"),
            ("[zenoh]\nlisten = 'tcp/127.0.0.1:1'\n", "array"),
            ("[zenoh\n", "line 1"),
        ],
    )
    def test_bad_configs_raise_one_line(self, text: str, why: str) -> None:
        """Every kind of mistake gives a ConfigError naming the file and saying what is wrong."""
        with pytest.raises(ConfigError, match=r"robot\.toml: ") as info:
            parse_config(text, "robot.toml")
        assert why in str(info.value)
        assert "\n" not in str(info.value)

    def test_missing_file_is_a_config_error(self, tmp_path: Path) -> None:
        """An unreadable path is reported as such, not as a traceback."""
        with pytest.raises(ConfigError, match="cannot read"):
            load_config(tmp_path / "absent.toml")


class TestCommandLine:
    def run(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "daemon", "run", *args],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=20,  # (a daemon that starts instead of refusing runs until this)
        )

    def test_unknown_key_exits_78_with_one_line(self, tmp_path: Path) -> None:
        """`lidarloc run --config BAD` exits 78 and prints exactly one line, no traceback."""
        bad = tmp_path / "bad.toml"
        bad.write_text("[lidar]\nmodel = 'rplidar'\nspeed = 3\n")
        result = self.run("--config", str(bad))
        assert result.returncode == 78
        assert result.stdout == ""
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1
        assert "unknown field `speed`" in lines[0]

    def assert_exits_78_naming(self, result: subprocess.CompletedProcess[str], name: str) -> None:
        assert result.returncode == 78, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and name in lines[0], result.stderr
        assert "Traceback" not in result.stderr

    def test_missing_tls_certificate_exits_78_naming_it(self, tmp_path: Path) -> None:
        """A certificate the Zenoh JSON5 names but that does not exist is a bad configuration:
        exit 78 and one line naming it (Zenoh itself would only fail to connect, silently)."""
        (tmp_path / "zenoh.json5").write_text(
            "{ transport: { link: { tls: {\n"
            f"  root_ca_certificate: '{tmp_path / 'missing-ca.pem'}',\n"
            "} } } }\n"
        )
        robot = tmp_path / "robot.toml"
        robot.write_text('[zenoh]\nlisten = []\nconfig_file = "zenoh.json5"\n')
        self.assert_exits_78_naming(self.run("--config", str(robot)), "missing-ca.pem")

    def test_missing_zenoh_file_exits_78_naming_it(self, tmp_path: Path) -> None:
        """A config_file that does not exist exits 78 with one line naming it."""
        robot = tmp_path / "robot.toml"
        robot.write_text('[zenoh]\nlisten = []\nconfig_file = "absent.json5"\n')
        self.assert_exits_78_naming(self.run("--config", str(robot)), "absent.json5")

    def test_sim_link_in_a_missing_folder_exits_78(self, tmp_path: Path) -> None:
        """The simulated lidar's symlink cannot be made in a folder that does not exist: 78."""
        robot = tmp_path / "robot.toml"
        robot.write_text(f'[sim]\nlink = "{tmp_path}/no-such-dir/lidar"\n[zenoh]\nlisten = []\n')
        self.assert_exits_78_naming(self.run("--config", str(robot)), "no-such-dir")

    @pytest.mark.skipif(
        Path("/etc/lidarloc/tls/fleet-ca.pem").exists(), reason="this host has the fleet's PKI"
    )
    def test_the_robots_config_without_its_certificates_exits_78(self) -> None:
        """deploy/lidarloc.toml on a host without the fleet's certificates does not start
        silently: it names the first missing one."""
        result = self.run("--config", str(ROOT / "deploy" / "lidarloc.toml"))
        self.assert_exits_78_naming(result, "/etc/lidarloc/tls/fleet-ca.pem")

    def test_print_config_prints_the_effective_config(self, tmp_path: Path) -> None:
        """--print-config prints TOML with the file's values and every default, and exits 0."""
        path = tmp_path / "r.toml"
        path.write_text("[robot]\nid = 'r9'\n")
        result = self.run("--config", str(path), "--print-config")
        assert result.returncode == 0, result.stderr
        config = parse_config(result.stdout)
        assert config.robot.id == "r9"
        assert config.zenoh == Config().zenoh


def test_a_bad_kernels_choice_exits_78_with_one_line(tmp_path: Path) -> None:
    """LIDARLOC_KERNELS is configuration too: a value that names no kernels is refused the way a
    bad file is (one line, 78), before any device is opened, not with a traceback."""
    import os

    env = dict(os.environ, LIDARLOC_KERNELS="fortran")
    config = tmp_path / "bad.toml"
    config.write_text('[lidar]\nmodel = "rplidar"\nport = "/nonexistent/lidar"\n')
    proc = subprocess.run(
        [sys.executable, "-m", "daemon", "run", "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert proc.returncode == 78, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.startswith("lidarloc:")]
    assert lines == ["lidarloc: LIDARLOC_KERNELS='fortran': expected one of auto, numba, numpy"]
    assert "Traceback" not in proc.stderr
