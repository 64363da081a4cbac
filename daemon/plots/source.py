"""Where the pictures' scans come from: a CARMEN log, or the simulator (`sim:SCENARIO`), so that a
fresh clone can draw without the shared logs."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from estimator.mapping.model import Map
from estimator.scan import Scan
from estimator.types import Pose2

SIM_PREFIX = "sim:"
SIM_SENSOR = "rplidar"  # the embedded default's lidar


class SourceError(ValueError):
    """A source that cannot be read (unknown scenario, unreadable log)."""


@dataclass(frozen=True, slots=True, eq=False)
class SourceScan:
    """One scan of a source.

    Attributes:
        stamp_s: its stamp in the source's clock (the log's; the simulation's from 0).
        scan: the scan, laser frame.
        mount: the laser's pose on the robot (base_link → laser).
    """

    stamp_s: float
    scan: Scan
    mount: Pose2


def source_name(spec: str) -> str:
    """A short name for titles: the scenario, or the log file's name without .gz/.clf."""
    if spec.startswith(SIM_PREFIX):
        return f"sim {spec[len(SIM_PREFIX) :]}"
    name = Path(spec).name
    for suffix in (".gz", ".clf", ".log"):
        name = name.removesuffix(suffix)
    return name


def iter_source(
    spec: str, *, limit: int = 0, skipped: list[Exception] | None = None
) -> Iterator[SourceScan]:
    """The scans of `spec`: a CARMEN log path, or `sim:SCENARIO` (drivers.sim.scenarios).

    Args:
        spec: the source.
        limit: stop after this many scans (0: all; a scenario ends with its route).
        skipped: a log's malformed lines are skipped into it (numbered as `eval` numbers the
            scans); without it they are an error.

    Raises:
        SourceError: unknown scenario, missing or malformed log (raised as the scans are read).
    """
    if spec.startswith(SIM_PREFIX):
        yield from _iter_sim(spec[len(SIM_PREFIX) :], limit)
        return
    from daemon.replay import LogReplay
    from drivers.carmen import LogError

    log = LogReplay(Path(spec), tolerant=skipped is not None)
    try:
        for k, item in enumerate(log):
            if limit and k >= limit:
                break
            yield SourceScan(item.log_stamp_s, item.scan, item.mount)
    except (OSError, EOFError, LogError) as exc:
        raise SourceError(f"{spec}: {exc}") from None
    if skipped is not None:
        skipped.extend(log.skipped)


def _iter_sim(name: str, limit: int) -> Iterator[SourceScan]:
    from drivers.sim.scenarios import SCENARIOS, make_scenario
    from drivers.sim.sensor import SENSORS
    from drivers.sim.simulator import Simulator

    if name not in SCENARIOS:
        raise SourceError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    scenario = make_scenario(name)
    sensor = SENSORS[SIM_SENSOR]
    sim = Simulator(scenario.world, scenario.motion, sensor, seed=0)
    n = int(scenario.duration_s * sensor.rate_hz)
    for k in range(n if not limit else min(n, limit)):
        s = sim.scan(k)
        yield SourceScan(s.start_s, s.to_scan(), sim.mount)


def load_map_dir(path: Path) -> Map:
    """The map in folder `path`, read by the maps issue's loader (`maps.load_map`), imported
    only when a map is asked for.

    Raises:
        SourceError: no such folder, no loader in this install, or the loader refused it.
    """
    import importlib

    if not path.is_dir():
        raise SourceError(f"{path}: not a map folder (map.yaml + map.pgm)")
    loader = None
    for module in ("maps", "daemon.maps"):
        try:
            loader = getattr(importlib.import_module(module), "load_map", None)
        except ImportError:
            continue
        if loader is not None:
            break
    if loader is None:
        raise SourceError("this install cannot read maps yet (no maps.load_map)")
    try:
        m = loader(path)
    except (OSError, ValueError) as exc:
        raise SourceError(f"{path}: {exc}") from None
    if not isinstance(m, Map):
        raise SourceError(f"{path}: the map loader returned {type(m).__name__}, not a Map")
    return m


__all__ = ["SIM_PREFIX", "SourceError", "SourceScan", "iter_source", "load_map_dir", "source_name"]
