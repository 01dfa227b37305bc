"""CAV traffic counts SUMO's collisions, not the vehicles in them (SUMO 1.28 through
libsumo): a leader stopped dead in front of its follower gives one collision of two CAVs."""

from __future__ import annotations

from perl_sumo.experiments.cav_control import CavTraffic
from perl_sumo.experiments.cav_run import collisions
from perl_sumo.scenario.sumo_block import CavConfig
from perl_sumo.sim.sumo.bridge import SumoBackend
from perl_sumo.sim.sumo.command import SumoRun, sumo_args
from tests.test_cav_traffic import CONFIG, ROUTES, corridor, route_file


def test_cav_collisions_counts_sumos_collisions_and_lists_the_vehicles_apart(tmp_path):
    vehicles = "\n".join(
        f'  <vehicle id="p{i}" type="rf" route="through" depart="{20 + i}" departLane="0" '
        f'departSpeed="25"/>'
        for i in range(2)
    )
    routes = ROUTES.replace(ROUTES[ROUTES.index("  <flow") : ROUTES.index("{vehicles}")], "")
    sumocfg = route_file(tmp_path, routes.format(vehicles=vehicles))
    scenario = corridor(CavConfig(vtypes=("rf",), catchup_dist_m=100.0), 20.0, 40.0, sumocfg)
    out = tmp_path / "collisions.xml"
    backend = SumoBackend()
    cav = CavTraffic(scenario, "mpc", CONFIG.errors["none"], 0, backend)
    backend.start(sumo_args(sumocfg, 0.1, SumoRun(seed=0, collision_output=out), None))
    stopped_at = None
    try:
        for k in range(600):
            time_s = round(k * 0.1, 9)
            cav.step(time_s)
            if stopped_at is None and cav.manager.role("p1") == "follower":
                stopped_at = time_s  # p0 stops dead (no deceleration limit): p1 runs into it
                backend.api.vehicle.setSpeedMode("p0", 0)
                backend.api.vehicle.setSpeed("p0", 0.0)
            backend.step()
        cav.count_collisions()
    finally:
        backend.close()
    assert stopped_at is not None
    entries = collisions(out)
    assert entries and set(entries) <= {("p1", "p0")}
    assert cav.counts["cav_collisions"] == len(entries)  # collisions, not 2 vehicles each
    assert cav.collided == {"p0", "p1"}
    metrics = cav.metrics()
    assert metrics["cav_collisions"] == len(entries) and metrics["cav_collided_vehicles"] == 2
