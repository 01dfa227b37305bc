"""SUMO's own platooning plugin, simpla (shipped in SUMO's ``tools``), as the CAV-traffic
baseline ``simpla``: the CAVs of the same share and seed driven by SUMO's CACC, formed into
platoons by simpla's manager instead of ours, without an MPC.

* **One process per run.** simpla keeps its state in module globals (its manager, its
  configuration, its vType table; ``simpla._config.load`` adds to the last run's vType map) and
  drives TraCI through ``import traci``. :func:`run_isolated` runs the whole baseline run in a
  fresh process (``spawn``) that sets ``LIBSUMO_AS_TRACI`` before anything imports ``traci``, so
  simpla's ``traci`` is libsumo (the simulation :class:`~perl_sumo.sim.sumo.bridge.SumoBackend`
  runs in that process) and never the socket TraCI, and its globals die with the run.
* **Order in a step.** simpla registers the vehicles whose vType contains its selector when
  they depart (its step listener, run inside ``simulationStep``). The CAV draw must switch a
  drawn CAV to the selected vType before that: :class:`Simpla` registers the fleet's
  ``update`` (tag the departures) as a step listener before simpla's own.
* **Parameters** (:func:`simpla_config`, from ``sumo.cavs``): ``maxVehicles`` =
  ``max_platoon_size``, ``catchupDist`` = ``catchup_dist_m``, ``maxPlatoonGap`` =
  ``join_gap_m``, ``platoonSplitTime`` = ``split_time_s``, ``useHeadway`` false (distance
  thresholds, as ours); simpla has no split gap of its own (it splits at ``maxPlatoonGap``
  held ``platoonSplitTime``), so ``split_gap_m`` has no counterpart. Its other parameters keep
  simpla's defaults (control rate 1 Hz, catch-up speed factor 1.1, lane advice).
* **vTypes** (:func:`simpla_vtype_xml`): simpla switches a CAV between four vTypes by its mode;
  all four are ``cavs.vtype``'s attributes with SUMO's CACC matched to the scenario's spacing
  policy (the ``sumo:cacc`` baseline's), so a free CAV drives as a ``sumo:cacc`` CAV and simpla
  adds only the platoon logic: :data:`ORIGINAL` (free), :data:`LEADER`, :data:`FOLLOWER`,
  :data:`CATCHUP` (catching up; its follower too), differing in colour only.
* **Roles** (:meth:`Simpla.roles`) from the vType simpla gave each CAV: ``free``, ``leader``,
  ``follower``, ``joining`` (catching up), and its platoon id (``simpla:<n>``) unless free.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, TypeVar
from xml.sax.saxutils import quoteattr

from perl_sumo.scenario.schema import Scenario
from perl_sumo.sim.sumo.baselines import default_params
from perl_sumo.sim.sumo.bridge import libsumo_as_traci, traci_as_libsumo
from perl_sumo.sim.sumo.files import find_vtype, read_sumocfg

SIMPLA = "simpla"
"""The controller name of the baseline."""
ORIGINAL = "simpla_cav"
"""A CAV's vType while simpla has it free (and the vType simpla selects CAVs by)."""
LEADER = "simpla_cav_leader"
FOLLOWER = "simpla_cav_follower"
CATCHUP = "simpla_cav_catchup"
ROLES = {ORIGINAL: "free", LEADER: "leader", FOLLOWER: "follower", CATCHUP: "joining"}
"""A CAV's role by the vType simpla gave it."""
COLOURS = {ORIGINAL: "200,200,200", LEADER: "0,0,255", FOLLOWER: "0,200,0", CATCHUP: "255,128,0"}

T = TypeVar("T")


def simpla_config(scenario: Scenario) -> str:
    """simpla's configuration file for ``scenario``'s ``sumo.cavs`` (module doc)."""
    assert scenario.sumo is not None and scenario.sumo.cavs is not None
    cfg = scenario.sumo.cavs
    values = {
        "vehicleSelectors": ORIGINAL,
        "maxVehicles": str(cfg.max_platoon_size),
        "catchupDist": f"{cfg.catchup_dist_m:g}",
        "maxPlatoonGap": f"{cfg.join_gap_m:g}",
        "platoonSplitTime": f"{cfg.split_time_s:g}",
        "useHeadway": "false",
        "verbosity": "0",
    }
    lines = [f"    <{k} value={quoteattr(v)}/>" for k, v in values.items()]
    lines.append(
        f'    <vTypeMap original="{ORIGINAL}" leader="{LEADER}" follower="{FOLLOWER}" '
        f'catchup="{CATCHUP}" catchupFollower="{FOLLOWER}"/>'
    )
    body = "\n".join(lines)
    head = "<!-- written by perl_sumo.sim.sumo.simpla -->\n<configuration>\n"
    return f"{head}{body}\n</configuration>\n"


def simpla_vtype_xml(scenario: Scenario, sumocfg: Path) -> str:
    """The additional file with simpla's four CAV vTypes (module doc)."""
    assert scenario.sumo is not None and scenario.sumo.cavs is not None
    base = find_vtype(read_sumocfg(sumocfg), scenario.sumo.cavs.vtype) or {}
    params = default_params("CACC", scenario.spacing_rule, scenario.leader.speed_mps)
    attrs = {k: v for k, v in base.items() if k not in ("id", "carFollowModel", "color")}
    attrs = {**attrs, "carFollowModel": "CACC", **{k: str(v) for k, v in params.items()}}
    rows = []
    for vtype, colour in COLOURS.items():
        body = " ".join(f"{k}={quoteattr(v)}" for k, v in {"id": vtype, **attrs}.items())
        rows.append(f'    <vType {body} color="{colour}"/>')
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<!-- written by perl_sumo.sim.sumo.simpla: simpla's CAV vTypes -->\n"
        "<additional>\n" + "\n".join(rows) + "\n</additional>\n"
    )


_isolated = False
"""Whether this process was started by :func:`run_isolated`."""


def _start_process() -> None:
    global _isolated
    _isolated = True
    libsumo_as_traci()


def isolated() -> bool:
    """Whether this process is one :func:`run_isolated` started."""
    return _isolated


def run_isolated(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` in a fresh process of its own (module doc); its result pickled back."""
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=context, initializer=_start_process) as pool:
        return pool.submit(fn, *args).result()


class Simpla:
    """simpla on the running libsumo simulation: :meth:`load` once SUMO runs, :meth:`roles`
    each step; ``tag`` (the CAV draw's tagging of departures) runs in every
    ``simulationStep`` before simpla's manager (module doc)."""

    def __init__(self, tag: Callable[[], None]):
        self.tag = tag
        self._simpla: Any = None

    def load(self, config_path: Path) -> None:
        """Register ``tag`` and load simpla with its configuration file."""
        traci = traci_as_libsumo()
        tag = self.tag

        class Tagger(traci.StepListener):  # type: ignore[name-defined]
            def step(self, t: float = 0.0) -> bool:
                tag()
                return True

        traci.addStepListener(Tagger())
        import simpla  # type: ignore[import-untyped]

        simpla.load(str(config_path))
        self._simpla = simpla

    def stop(self) -> None:
        """Stop simpla's manager (before SUMO closes)."""
        if self._simpla is not None:
            self._simpla.stop()
            self._simpla = None

    def roles(self, types: dict[str, str]) -> dict[str, tuple[str, str]]:
        """Each CAV's (platoon id, role) from its vType (``types``: id -> vType)."""
        out = {}
        for vid, vtype in types.items():
            role = ROLES.get(vtype, "free")
            pid = "" if role == "free" else f"simpla:{self._simpla.getPlatoonID(vid)}"
            out[vid] = (pid, role)
        return out
