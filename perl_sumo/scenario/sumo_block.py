"""The scenario's ``sumo`` block: where and how the platoon runs in SUMO (a frozen dataclass,
part of the typed configuration of :mod:`perl_sumo.scenario.schema`)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CavConfig:
    """Connected automated vehicles (CAVs) in the background demand, and how they platoon
    (:mod:`perl_sumo.platoons`): the ``sumo.cavs`` block."""

    share: float = 0.0
    """Share of the background vehicles that are CAVs (0..1): each vehicle is drawn a CAV, in
    SUMO's departure order, from a seeded stream of its own (the run's seed; no other draw
    changes); ``0``: none drawn (the reference run)."""
    vtypes: tuple[str, ...] = ()
    """Vehicles of these route-file vTypes are CAVs whatever the draw (a route-file platoon)."""
    vtype: str = "cav"
    """The vType a drawn CAV is switched to when it departs (defined in the route files)."""
    max_platoon_size: int = 10
    """Most vehicles of one platoon, the leader counted (simpla's ``maxVehicles``)."""
    catchup_dist_m: float = 50.0
    """A CAV joins the platoon (or free CAV) directly ahead of it on its lane when the gap to
    its tail is at most this (simpla's ``catchupDist``) [m]."""
    join_gap_m: float = 15.0
    """A joining CAV counts as a follower once its gap to its predecessor is at most this
    (simpla's ``maxPlatoonGap``) [m]."""
    split_gap_m: float = 30.0
    """A follower whose gap to its predecessor stays above this for ``split_time_s`` splits
    off with the vehicles behind it [m]."""
    split_time_s: float = 3.0
    """How long a gap above ``split_gap_m``, a foreign vehicle inside the platoon, or a joining
    CAV not yet within ``join_gap_m`` must last before the platoon splits (simpla's
    ``platoonSplitTime``) [s]."""
    joins: tuple[str, ...] = ("tail",)
    """How CAVs join platoons: ``tail`` (at the tail of the platoon ahead on their lane),
    ``middle`` (from the lane beside, between two members: the one behind opens the gap) and
    ``front`` (from the lane beside, ahead of the leader); tail joins are always on."""
    lane_change_wait_s: float = 5.0
    """How long a platoon whose leader changed lanes waits for every follower's gap in the
    target lane to be free before it splits ahead of the first blocked follower [s]."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.share <= 1.0:
            raise ValueError(f"share must be within 0..1, got {self.share}")
        if not self.vtype:
            raise ValueError("vtype must name the CAV vType")
        if self.max_platoon_size < 2:
            raise ValueError(f"max_platoon_size must be >= 2, got {self.max_platoon_size}")
        unknown = set(self.joins) - {"tail", "middle", "front"}
        if unknown:
            raise ValueError(f"joins must be of tail, middle, front, got {sorted(unknown)}")
        keys = ("catchup_dist_m", "join_gap_m", "split_gap_m", "split_time_s")
        for key in (*keys, "lane_change_wait_s"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key} must be > 0, got {getattr(self, key)}")
        if self.join_gap_m > self.catchup_dist_m:
            raise ValueError(
                f"join_gap_m ({self.join_gap_m:g}) must be <= catchup_dist_m "
                f"({self.catchup_dist_m:g})"
            )
        if self.split_gap_m < self.join_gap_m:
            raise ValueError(
                f"split_gap_m ({self.split_gap_m:g}) must be >= join_gap_m "
                f"({self.join_gap_m:g}): a joined follower would split at once"
            )


@dataclass(frozen=True)
class SumoScenario:
    """Where and how the platoon runs in SUMO. Paths are relative to the YAML file's folder."""

    sumocfg: str = ""
    """The SUMO configuration (network, routes, background traffic) [path]."""
    route: str = "platoon_route"
    """Route the inserted platoon drives (defined in the configuration's route files)."""
    vtype: str = "cav"
    """Vehicle type of the inserted platoon vehicles."""
    leader: str = ""
    """Id of a vehicle of the route files to take over as leader; empty: insert ``leader``."""
    followers: tuple[str, ...] = ()
    """Ids of vehicles of the route files to take over as followers, front to back; empty:
    insert ``f1``..``fI`` (or use ``follower_prefix``)."""
    follower_prefix: str = ""
    """Take over as followers the vehicles whose id starts with this, in departure order."""
    follower_vtype: str = ""
    """Take over as followers the vehicles of this vType, in departure order."""
    depart_s: float = 0.0
    """Simulation time at which the platoon is inserted or taken over [s]."""
    depart_pos_m: float | None = None
    """Leader's insertion position on the route's first edge [m]; null: I x spacing + 10 (room
    for the followers behind it)."""
    depart_lane: int = 0
    """Lane index of the route's first edge the platoon is inserted on (0 = rightmost)."""
    wait_timeout_s: float = 3600.0
    """Longest simulation time to wait after ``depart_s`` for room to insert the platoon or for
    the vehicles to take over to depart; then the run fails [s]."""
    lookahead_m: float = 200.0
    """How far ahead of each follower a vehicle directly ahead (a cut-in) is looked for [m]."""
    fcd_gzip: bool = False
    """Write the FCD output gzipped."""
    fcd: str = "platoon"
    """Which vehicles the FCD output holds: ``platoon`` (the leader and the followers, through
    SUMO's ``--device.fcd.explicit``) or ``all`` (every vehicle)."""
    formation_timeout_s: float = 120.0
    """Take-over: longest simulation time to wait, once every platoon vehicle is driving, for
    the platoon to form (one lane, in order, gaps within ``gap_tolerance_m``, no other vehicle
    inside); then the run ends ``aborted: platoon did not form (...)`` [s]."""
    gap_tolerance_m: float = 25.0
    """Take-over: largest difference between a taken-over follower's spacing (front to front,
    along its route) and ``spacing_m`` for the platoon to count as formed [m]."""
    signal_lookahead_m: float = 150.0
    """How far ahead of each follower a red or yellow traffic light is a stop constraint for the
    MPC (its stop line as a standing obstacle) [m]."""

    cavs: CavConfig | None = None
    """CAVs in the background demand that form platoons, each under PERL (the ``cavs`` keys);
    null: none, the scenario's one platoon alone."""
    kpi_edges: tuple[str, ...] = ()
    """Edges whose SUMO edgeData (flow, speed, density over the measurement window) each run
    writes to ``edgedata.xml``; empty: none (tripinfo with emissions, and the every-edge
    edgeData of the window's KPIs, are written in every SUMO run)."""
    kpi_sections: tuple[str, ...] = ()
    """Cross-sections whose flow over the measurement window [veh/h] the record gives: edge
    ids; a vehicle passes when it leaves the edge downstream or ends its trip on it."""
    kpi_period_s: float = 1.0
    """Interval of SUMO's edgeData: the measurement window begins at the first interval
    boundary at or after control starts [s]."""
    kpi_window_s: float | None = None
    """Length of the measurement window from control start [s]; null: to the run's end."""
    follower_speed_factor: float = 1.2
    """The followers' vType ``speedFactor`` under every controller, the reference run's
    included (a copy of ``vtype`` with it): their desired speed, against which SUMO measures
    their time loss, is this x the lane's speed limit for all, and a SUMO baseline such as IDM
    can close a gap behind a leader that drives at the limit (the leader keeps ``vtype``'s)."""
    near_miss_gap_m: float = 2.0
    """A follower's bumper-to-bumper gap to its platoon predecessor below this is a near miss
    [m]."""
    near_miss_ttc_s: float = 1.5
    """A follower's time to collision with its platoon predecessor below this is a near miss
    [s]."""
    extra_args: tuple[str, ...] = ()
    """More SUMO options for every run, as on SUMO's command line (``["--time-to-teleport",
    "300", "--lateral-resolution", "0.8"]``); an output option (``--summary-output s.xml``)
    writes into the run folder (a file name only). Refused in one line: an option SUMO does
    not know, those perl-sumo sets (``--seed``, ``--step-length``, ``--fcd-output``,
    ``--scale`` (``demand_scale``), ``--error-log``, ``--step-method.ballistic``, ...), the
    scenario's inputs (``--net-file``, ``--route-files``, ``--additional-files``: in the
    ``.sumocfg``) and those that would end SUMO early or write outside the run folder
    (``--end``, ``--save-configuration``, ``--output-prefix``, ``--save-state.*``, ...)."""
    fcd_format: str = "xml"
    """Format of SUMO's FCD output: ``xml`` (``fcd.xml``) or ``parquet`` (``fcd.parquet``,
    SUMO's native Parquet writer; needs a SUMO built with Parquet, as ``eclipse-sumo`` 1.29)."""
    demand_scale: float = 1.0
    """Scale of the route files' demand (SUMO's ``--scale``: 2 inserts every vehicle twice, 0.5
    half of them); 1: the files' demand."""

    def __post_init__(self) -> None:
        if not self.sumocfg:
            raise ValueError("sumocfg is required in a sumo block")
        if self.depart_s < 0:
            raise ValueError(f"depart_s must be >= 0, got {self.depart_s}")
        if not (math.isfinite(self.demand_scale) and self.demand_scale > 0):
            raise ValueError(f"demand_scale must be > 0 and finite, got {self.demand_scale}")
        if self.depart_lane < 0:
            raise ValueError(f"depart_lane must be >= 0, got {self.depart_lane}")
        if self.depart_pos_m is not None and self.depart_pos_m < 0:
            raise ValueError(
                f"depart_pos_m must be >= 0 (or null: I x spacing + 10), got {self.depart_pos_m}"
            )
        if not self.wait_timeout_s >= 0:
            raise ValueError(f"wait_timeout_s must be >= 0, got {self.wait_timeout_s}")
        if not self.lookahead_m > 0:
            raise ValueError(f"lookahead_m must be > 0, got {self.lookahead_m}")
        if self.fcd not in ("platoon", "all"):
            raise ValueError(f"fcd must be 'platoon' or 'all', got {self.fcd!r}")
        if not self.formation_timeout_s >= 0:
            raise ValueError(f"formation_timeout_s must be >= 0, got {self.formation_timeout_s}")
        if not self.gap_tolerance_m >= 0:
            raise ValueError(f"gap_tolerance_m must be >= 0, got {self.gap_tolerance_m}")
        if not self.signal_lookahead_m >= 0:
            raise ValueError(f"signal_lookahead_m must be >= 0, got {self.signal_lookahead_m}")
        if not self.follower_speed_factor > 0:
            raise ValueError(f"follower_speed_factor must be > 0, got {self.follower_speed_factor}")
        if not self.kpi_period_s > 0:
            raise ValueError(f"kpi_period_s must be > 0, got {self.kpi_period_s}")
        if self.kpi_window_s is not None and not self.kpi_window_s > 0:
            raise ValueError(
                f"kpi_window_s must be > 0 (or null: to the end), got {self.kpi_window_s}"
            )
        if not (self.near_miss_gap_m >= 0 and self.near_miss_ttc_s >= 0):
            raise ValueError("near_miss_gap_m and near_miss_ttc_s must be >= 0")
        if isinstance(self.extra_args, str) or not all(isinstance(a, str) for a in self.extra_args):
            raise ValueError(f"extra_args must be a list of strings, got {self.extra_args!r}")
        if self.fcd_format not in ("xml", "parquet"):
            raise ValueError(f"fcd_format must be 'xml' or 'parquet', got {self.fcd_format!r}")
        if self.fcd_format == "parquet" and self.fcd_gzip:
            raise ValueError("fcd_gzip needs fcd_format 'xml' (Parquet is compressed already)")
        for edge in self.kpi_sections:
            if not edge or any(ch.isspace() for ch in edge):
                raise ValueError(f"kpi_sections: edge id {edge!r} is empty or has a space")
        if sum(map(bool, (self.followers, self.follower_prefix, self.follower_vtype))) > 1:
            raise ValueError("give one of followers, follower_prefix, follower_vtype")
        if (self.followers or self.follower_prefix or self.follower_vtype) and not self.leader:
            raise ValueError("taking over followers needs a leader id as well")
        if self.leader and not (self.followers or self.follower_prefix or self.follower_vtype):
            raise ValueError(
                "a taken-over leader needs followers, follower_prefix or follower_vtype"
            )
