"""The SUMO options and additional file that make SUMO write a run's traffic-level outputs.

SUMO measures the corridor itself; :mod:`perl_sumo.analysis.traffic` only reads what it wrote:

- **tripinfo** (``--tripinfo-output``): one ``<tripinfo>`` per vehicle with its travel time
  (``duration``), time loss (``timeLoss``, the time lost against driving at its desired speed),
  waiting time and route length; with ``--tripinfo-output.write-unfinished`` the vehicles still
  on the road at the end are written too (``arrival="-1"``, ``duration`` and ``routeLength`` so
  far). The emissions device on every vehicle (``--device.emissions.probability 1``) adds an
  ``<emissions>`` child: CO2, CO, HC, NOx, PMx [mg], fuel [mg] and electricity [Wh] over the
  trip, by the vehicle's vType ``emissionClass``. A vType without one gets SUMO's default,
  which in SUMO 1.28 depends on its vClass (HBEFA 4.2, the default model since SUMO 1.23):
  ``HBEFA4/PC_petrol_Euro-4`` for ``passenger`` (and SUMO's ``DEFAULT_VEHTYPE``),
  ``HBEFA4/RT_le7.5t_Euro-VI_A-C`` for ``truck`` (measured with ``vehicletype.getEmissionClass``).
- **edgeData / laneData** (a ``<edgeData>`` / ``<laneData>`` in an additional file, restricted
  to the chosen edges): per edge (lane) and interval ``flow`` [veh/h], ``speed`` [m/s],
  ``density`` [veh/km], ``laneDensity`` [veh/km/lane], ``occupancy`` [%], ``traveltime`` [s],
  ``timeLoss``, ``waitingTime`` [s], ``entered`` / ``left`` [veh].
- **network data** (``network``): the same edgeData on every edge of the network, and an
  emissions edgeData (``type="emissions"``: ``CO2_abs``, ``fuel_abs`` [mg] per edge and
  interval), both on the grid of ``period_s`` from ``begin_s``: the measurement window of
  :func:`perl_sumo.analysis.traffic.window_kpis` is a union of their intervals, so every
  vehicle-second, metre, second of time loss and milligram of CO2 inside it is SUMO's own, the
  vehicles that arrived and those still driving alike.
- **signal states** (``signals``: a ``<timedEvent type="SaveTLSSwitchStates">`` in the
  additional file): SUMO writes every traffic light's state string each time it changes
  (``<tlsState time id programID phase state/>``, the first at the simulation's begin), as the
  run drove it: actuated and re-programmed lights included
  (:mod:`perl_sumo.analysis.signal_states` reads it).

:func:`traffic_files` names the files next to a run's file stem, :func:`write_additional`
writes the meanData definitions, :func:`sumo_options` gives the command-line options.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from perl_sumo.errors import ConfigError

TRIPINFO_SUFFIX = ".tripinfo.xml"
EDGEDATA_SUFFIX = ".edgedata.xml"
LANEDATA_SUFFIX = ".lanedata.xml"
NETDATA_SUFFIX = ".netdata.xml"
NETEMISSIONS_SUFFIX = ".netemissions.xml"
SIGNALS_SUFFIX = ".signals.xml"
ADDITIONAL_SUFFIX = ".traffic.add.xml"

EDGEDATA_ID = "perl_sumo_edges"
"""The ``id`` of the edgeData definition (the ``id`` of every ``<interval>`` it writes)."""
LANEDATA_ID = "perl_sumo_lanes"
"""The ``id`` of the laneData definition."""
NETDATA_ID = "perl_sumo_network"
"""The ``id`` of the every-edge edgeData definition."""
NETEMISSIONS_ID = "perl_sumo_network_emissions"
"""The ``id`` of the every-edge emissions edgeData definition."""


@dataclass(frozen=True)
class TrafficOutputs:
    """Which of SUMO's own traffic outputs a run requests."""

    tripinfo: bool = True
    """SUMO's tripinfo output of every vehicle (unfinished ones included), with the emissions
    device on every vehicle."""
    edges: tuple[str, ...] = ()
    """Edge ids whose edgeData (flow, speed, density) SUMO writes; empty: no edgeData."""
    lanes: bool = False
    """Also write laneData for every lane of ``edges``."""
    begin_s: float | None = None
    """Start of the edge/lane data [s, SUMO time]; None: the simulation's begin."""
    end_s: float | None = None
    """End of the edge/lane data [s, SUMO time]; None: the simulation's end (or the close)."""
    period_s: float | None = None
    """Aggregation interval of the edge/lane data [s]; None: one interval from begin to end."""
    network: bool = False
    """Also write edgeData and emissions edgeData of every edge of the network (the
    measurement window's totals)."""
    signals: bool = False
    """Also write every traffic light's states as SUMO switches them (SaveTLSSwitchStates)."""

    def __post_init__(self) -> None:
        if isinstance(self.edges, str):
            raise ConfigError(
                f"traffic outputs: edges must be a list of edge ids, got {self.edges!r}"
            )
        for edge in self.edges:
            if not edge or any(ch.isspace() for ch in edge):
                raise ConfigError(f"traffic outputs: edge id {edge!r} is empty or has a space")
        if self.lanes and not self.edges:
            raise ConfigError("traffic outputs: lanes needs edges to take the lanes of")
        for name in ("begin_s", "end_s", "period_s"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ConfigError(f"traffic outputs: {name} must be finite, got {value}")
        if self.begin_s is not None and self.begin_s < 0:
            raise ConfigError(f"traffic outputs: begin_s must be >= 0, got {self.begin_s}")
        if self.period_s is not None and self.period_s <= 0:
            raise ConfigError(f"traffic outputs: period_s must be > 0, got {self.period_s}")
        if self.begin_s is not None and self.end_s is not None and self.end_s <= self.begin_s:
            raise ConfigError(
                f"traffic outputs: end_s ({self.end_s}) must be after begin_s ({self.begin_s})"
            )


@dataclass(frozen=True)
class TrafficFiles:
    """The files of a run's traffic outputs (None: not requested)."""

    tripinfo: Path | None
    """SUMO's tripinfo output [XML]."""
    edgedata: Path | None
    """SUMO's edgeData output of the chosen edges [XML]."""
    lanedata: Path | None
    """SUMO's laneData output of their lanes [XML]."""
    netdata: Path | None
    """SUMO's edgeData output of every edge [XML]."""
    netemissions: Path | None
    """SUMO's emissions edgeData output of every edge [XML]."""
    signals: Path | None
    """SUMO's traffic-light switch states (``<tlsStates>``) [XML]."""
    additional: Path | None
    """The additional file that defines the edge/lane data (an input of SUMO) [XML]."""

    def outputs(self) -> tuple[Path, ...]:
        """The files SUMO writes (not the additional file, which is its input)."""
        files = (
            self.tripinfo,
            self.edgedata,
            self.lanedata,
            self.netdata,
            self.netemissions,
            self.signals,
        )
        return tuple(p for p in files if p is not None)


def traffic_files(stem: Path, request: TrafficOutputs) -> TrafficFiles:
    """The files ``request`` produces, named ``<stem>.tripinfo.xml``, ``<stem>.edgedata.xml``,
    ``<stem>.lanedata.xml``, ``<stem>.netdata.xml``, ``<stem>.netemissions.xml``,
    ``<stem>.signals.xml`` and (their definitions) ``<stem>.traffic.add.xml``."""
    stem = Path(stem)

    def beside(suffix: str) -> Path:
        return stem.with_name(stem.name + suffix)

    return TrafficFiles(
        tripinfo=beside(TRIPINFO_SUFFIX) if request.tripinfo else None,
        edgedata=beside(EDGEDATA_SUFFIX) if request.edges else None,
        lanedata=beside(LANEDATA_SUFFIX) if request.lanes else None,
        netdata=beside(NETDATA_SUFFIX) if request.network else None,
        netemissions=beside(NETEMISSIONS_SUFFIX) if request.network else None,
        signals=beside(SIGNALS_SUFFIX) if request.signals else None,
        additional=(
            beside(ADDITIONAL_SUFFIX)
            if request.edges or request.network or request.signals
            else None
        ),
    )


def _mean_data(
    tag: str, data_id: str, out: Path, request: TrafficOutputs, kind: str | None = None
) -> str:
    """One meanData definition: on ``request.edges``, or every edge when ``kind`` is given
    (``traffic`` or ``emissions``: SUMO's ``type``)."""
    attrs = {"id": data_id, "file": str(Path(out).resolve())}
    if kind is None:
        attrs["edges"] = " ".join(request.edges)
    elif kind != "traffic":
        attrs["type"] = kind
    if request.begin_s is not None:
        attrs["begin"] = repr(float(request.begin_s))
    if request.end_s is not None:
        attrs["end"] = repr(float(request.end_s))
    if request.period_s is not None:
        attrs["period"] = repr(float(request.period_s))
    text = " ".join(f"{key}={quoteattr(value)}" for key, value in attrs.items())
    return f"    <{tag} {text}/>\n"


def write_additional(request: TrafficOutputs, files: TrafficFiles) -> Path | None:
    """Write the edgeData (and laneData) definitions and the signal-state event of ``request`` to
    ``files.additional`` (output paths absolute, so SUMO's working folder does not matter);
    None when there are none."""
    if files.additional is None:
        return None
    body = ""
    if files.edgedata is not None:
        body += _mean_data("edgeData", EDGEDATA_ID, files.edgedata, request)
    if files.lanedata is not None:
        body += _mean_data("laneData", LANEDATA_ID, files.lanedata, request)
    if files.netdata is not None:
        body += _mean_data("edgeData", NETDATA_ID, files.netdata, request, "traffic")
    if files.netemissions is not None:
        body += _mean_data("edgeData", NETEMISSIONS_ID, files.netemissions, request, "emissions")
    if files.signals is not None:  # every light (no source): their states as SUMO switches them
        dest = quoteattr(str(Path(files.signals).resolve()))
        body += f'    <timedEvent type="SaveTLSSwitchStates" dest={dest}/>\n'
    files.additional.parent.mkdir(parents=True, exist_ok=True)
    files.additional.write_text(
        f'<?xml version="1.0" encoding="UTF-8"?>\n<additional>\n{body}</additional>\n',
        encoding="utf-8",
    )
    return files.additional


def sumo_options(request: TrafficOutputs, files: TrafficFiles) -> list[str]:
    """SUMO command-line options for ``request``'s outputs. The additional file is *not* among
    them: a command-line ``--additional-files`` replaces the configuration's own, so the caller
    adds ``files.additional`` to the additional files it passes (after the configuration's)."""
    if not request.tripinfo:
        return []
    assert files.tripinfo is not None
    return [
        "--tripinfo-output",
        str(files.tripinfo),
        "--tripinfo-output.write-unfinished",
        "true",
        "--device.emissions.probability",
        "1",
    ]
