"""SUMO's car-following models as baselines: registry, desired-spacing parameters, the vType
file, and the plant's intercepted and native followers on the straight road."""

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import numpy as np
import pytest
from sumo_helpers import sumo_plant_at

from perl_sumo.errors import ConfigError
from perl_sumo.scenario.profiles import make_profile
from perl_sumo.scenario.schema import LeaderConfig
from perl_sumo.scenario.settings import Dynamics
from perl_sumo.scenario.spacing import SpacingRule
from perl_sumo.sim.sumo import baselines
from perl_sumo.sim.sumo.baselines import (
    INTERCEPTED,
    MODELS,
    default_params,
    equilibrium_spacing,
    speed_command,
    sumo_model,
    vtype_xml,
)
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.files import find_vtype, read_sumocfg
from perl_sumo.sim.sumo.plant import SPEED_MODE

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"
STRAIGHT_NET = ROOT / "sumo_scenarios" / "straight" / "straight.net.xml"
N, SPACING, SPEED, DT, LANE_SPEED = 4, 20.0, 15.0, 0.1, 36.0
CONSTANT = SpacingRule("constant", SPACING)
GAIN = 1.0 / 0.5  # Dynamics(tau_s=0.5): a+ = (u - v) / tau
S2 = ((2.0, 0.0), (5.5, -2.0), (5.5, 2.0), (2.0, 0.0))
# a time-gap policy with a minGap unlike the platoon vType's 2.5 m: 2 + 5 + 1.2 x 15 = 25 m
TIME_GAP = SpacingRule("time_gap", SPACING, s0_m=2.0, time_gap_s=1.2, vehicle_length_m=5.0)
TG_SPACING = 25.0


# ---------------------------------------------------------------- registry and parameters


def test_registry():
    assert {k: MODELS[k] for k in baselines.BASELINES} == {
        "krauss": "Krauss",
        "idm": "IDM",
        "acc": "ACC",
        "cacc": "CACC",
    }
    assert sumo_model("sumo:krauss") == "Krauss"
    assert sumo_model("sumo:EIDM") == sumo_model("eidm") == "EIDM"
    assert sumo_model("KraussPS") == "KraussPS" and sumo_model("w99") == "W99"
    assert {"Krauss", "IDM", "ACC", "CACC"} <= INTERCEPTED
    assert not {"W99", "EIDM", "Wiedemann"} & INTERCEPTED
    assert baselines.vtype_id("sumo:idm") == "perl_IDM"
    assert baselines.is_baseline("sumo:acc") and not baselines.is_baseline("mpc+q")


def test_unknown_model_is_one_line_with_the_valid_names():
    with pytest.raises(ConfigError) as info:
        sumo_model("sumo:kraus", "experiments.compare.controllers")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(
        "experiments.compare.controllers: unknown SUMO car-following "
        "model 'kraus' (did you mean 'sumo:krauss'? valid: sumo:krauss, sumo:idm, "
        "sumo:acc, sumo:cacc, "
    )
    assert "sumo:w99" in message and "sumo:kraussps" in message
    with pytest.raises(ConfigError, match="unknown SUMO car-following model 'Rail'"):
        sumo_model("Rail")


def test_default_params_by_hand():
    gap = SPACING - 5.0 - 2.5  # 12.5 m of SUMO gap (minGap excluded) at 20 m front to front
    assert float(default_params("krauss", CONSTANT, SPEED)["tau"]) == pytest.approx(gap / 15)
    assert float(
        default_params("KraussPS", SpacingRule("constant", 25.0), 10.0)["tau"]
    ) == pytest.approx(1.75)
    idm = default_params("idm", CONSTANT, SPEED, desired_speed_mps=LANE_SPEED)
    factor = math.sqrt(1 - (15 / 36) ** 4)
    assert float(idm["tau"]) == pytest.approx((15 * factor - 2.5) / 15)
    assert float(default_params("idm", CONSTANT, SPEED)["tau"]) == pytest.approx(gap / 15)
    delta2 = default_params("idm", CONSTANT, SPEED, desired_speed_mps=30.0, overrides={"delta": 2})
    assert float(delta2["tau"]) == pytest.approx((15 * math.sqrt(1 - 0.25) - 2.5) / 15)
    assert delta2["delta"] == "2"
    # ACC: d0(v) = max(0, min(75/v - 5, 2)): 0 at 15 m/s, 1.25 m at 12 m/s, 2 m at 10 m/s
    assert float(default_params("acc", CONSTANT, 15.0)["tau"]) == pytest.approx(gap / 15)
    assert float(default_params("acc", CONSTANT, 12.0)["tau"]) == pytest.approx(11.25 / 12)
    assert float(default_params("acc", CONSTANT, 10.0)["tau"]) == pytest.approx(10.5 / 10)
    cacc = default_params("cacc", CONSTANT, 10.0)
    assert float(cacc["tau"]) == pytest.approx(1.25)
    assert float(cacc["tauCACCToACC"]) == pytest.approx(1.05)
    assert float(default_params("w99", CONSTANT, SPEED)["cc1"]) == pytest.approx((12.5 - 4) / 15)
    assert default_params("krauss", CONSTANT, SPEED, overrides={"tau": 1.2}) == {"tau": "1.2"}
    with pytest.raises(ConfigError, match="leaves no positive tau"):
        default_params("krauss", SpacingRule("constant", 7.0), SPEED)
    with pytest.raises(ConfigError, match="reference speed must be > 0"):
        default_params("idm", CONSTANT, 0.0)
    with pytest.raises(ConfigError, match="equilibrium gap is unbounded"):
        default_params("idm", CONSTANT, 30.0, desired_speed_mps=30.0)


@pytest.mark.parametrize("model", ["krauss", "idm", "eidm", "acc", "cacc", "w99", "kraussps"])
@pytest.mark.parametrize("speed", [8.0, 15.0, 25.0])
def test_equilibrium_spacing_inverts_default_params(model, speed):
    params = default_params(model, CONSTANT, speed, desired_speed_mps=LANE_SPEED)
    assert equilibrium_spacing(model, params, speed, desired_speed_mps=LANE_SPEED) == pytest.approx(
        SPACING, abs=1e-6
    )
    if model == "cacc":  # behind a non-CACC vehicle: the ACC law with tauCACCToACC
        assert equilibrium_spacing(model, params, speed, behind_cacc=False) == pytest.approx(
            SPACING, abs=1e-6
        )


def test_time_gap_params_by_hand():
    krauss = default_params("krauss", TIME_GAP, SPEED)
    assert krauss == {"minGap": "2", "tau": "1.2"}  # tau = h, minGap = s0
    cacc = default_params("cacc", TIME_GAP, 10.0)
    # CACC: tau = h; behind a non-CACC vehicle ACC's law with d0(10 m/s) = 2 m: (12 - 2) / 10
    assert (float(cacc["tau"]), float(cacc["tauCACCToACC"])) == pytest.approx((1.2, 1.0))
    assert float(default_params("acc", TIME_GAP, 15.0)["tau"]) == pytest.approx(1.2)
    idm = default_params("idm", TIME_GAP, SPEED, desired_speed_mps=LANE_SPEED)
    factor = math.sqrt(1 - (15 / 36) ** 4)  # (s - L) factor = s0 + tau v at 25 m
    assert float(idm["tau"]) == pytest.approx((20.0 * factor - 2.0) / 15)
    # a zero standstill gap is allowed (minGap 0)
    zero = SpacingRule("time_gap", SPACING, s0_m=0.0, time_gap_s=1.0)
    assert default_params("krauss", zero, SPEED) == {"minGap": "0", "tau": "1"}


@pytest.mark.parametrize("model", ["krauss", "idm", "acc", "cacc", "w99"])
@pytest.mark.parametrize("speed", [8.0, 15.0, 25.0])
def test_equilibrium_spacing_is_the_time_gap_policy(model, speed):
    params = default_params(model, TIME_GAP, speed, desired_speed_mps=LANE_SPEED)
    want = 2.0 + 5.0 + 1.2 * speed
    assert equilibrium_spacing(model, params, speed, desired_speed_mps=LANE_SPEED) == pytest.approx(
        want, abs=1e-6
    )
    if model == "cacc":
        assert equilibrium_spacing(model, params, speed, behind_cacc=False) == pytest.approx(
            want, abs=1e-6
        )


def test_vtype_xml():
    base = {
        "id": "cav",
        "vClass": "passenger",
        "length": "5.00",
        "carFollowModel": "Krauss",
        "sigma": "0",
    }
    text = vtype_xml("perl_CACC", base, "sumo:cacc", {"tau": "0.8", "sigma": 0.1})
    root = ET.fromstring(text)
    assert root.tag == "additional"
    (node,) = list(root)
    assert node.tag == "vType"
    assert node.attrib == {
        "id": "perl_CACC",
        "vClass": "passenger",
        "length": "5.00",
        "carFollowModel": "CACC",
        "sigma": "0.1",
        "tau": "0.8",
    }
    assert find_vtype(read_sumocfg(STRAIGHT), "cav") == {
        "id": "cav",
        "vClass": "passenger",
        "length": "5.00",
        "minGap": "2.50",
        "accel": "3.00",
        "decel": "5.00",
        "emergencyDecel": "9.00",
        "sigma": "0",
        "speedFactor": "1",
        "speedDev": "0",
    }
    assert find_vtype(read_sumocfg(STRAIGHT), "nope") is None


def test_speed_command_inverts_the_lag():
    v, v_follow = np.array([15.0, 10.0]), np.array([14.8, 10.1])  # a_des = -2, +1 m/s^2
    u = speed_command(v_follow, v, DT, GAIN)
    np.testing.assert_allclose(GAIN * (u - v), [-2.0, 1.0])


def test_run_validation():
    assert SumoRun(follower_model="sumo:idm").follower_model == "IDM"
    assert SumoRun(
        follower_model="ACC", follower_model_params={"tau": 0.9}
    ).follower_model_params == (("tau", "0.9"),)
    with pytest.raises(ConfigError, match="unknown SUMO car-following model 'idn'"):
        SumoRun(follower_model="idn")
    with pytest.raises(ValueError, match="need a follower_model"):
        SumoRun(follower_model_params={"tau": "1"})


# ---------------------------------------------------------------- the plant in SUMO


def _plant(
    model,
    *,
    spacing=SPACING,
    phases=(),
    native=None,
    duration=60.0,
    params=None,
    sumocfg=STRAIGHT,
    **options,
):
    leader = (
        LeaderConfig(profile="phases", speed_mps=SPEED, phases=phases)
        if phases
        else LeaderConfig(profile="constant", speed_mps=SPEED)
    )
    if params is None:
        params = default_params(model, CONSTANT, SPEED, desired_speed_mps=LANE_SPEED)
    return sumo_plant_at(
        sumocfg,
        make_profile(leader, duration + 1.0),
        N,
        spacing,
        DT,
        Dynamics(tau_s=0.5),
        follower_model=model,
        follower_model_params=params,
        follower_native=native,
        depart_pos_m=300.0,
        **options,
    )


def _drive(plant, duration, command="lag"):
    """Run ``plant`` with its followers' model speeds as commands; the spacing per step."""
    state = plant.reset()
    spacing = [state.spacing]
    for _ in range(round(duration / DT)):
        follow = plant.follow_speeds(state)
        if follow is None:  # native: SUMO drives them
            u = state.v
        else:
            u = speed_command(follow, state.v, DT, GAIN) if command == "lag" else follow
        state = plant.step(u)
        spacing.append(state.spacing)
    return np.array(spacing)


@pytest.mark.parametrize("model", ["krauss", "idm", "acc", "cacc", "kraussps"])
def test_model_speed_at_the_reference_is_the_reference_speed(model):
    with _plant(model) as plant:
        state = plant.reset()
        np.testing.assert_allclose(plant.follow_speeds(state), SPEED, atol=2e-3)


@pytest.mark.parametrize("model", ["krauss", "idm", "acc", "cacc"])
def test_sumo_keeps_the_time_gap_spacing(model):
    # SUMO's own followSpeed at the time-gap spacing (25 m, minGap 2 m in the vType) is the
    # reference speed: each model's equilibrium is the policy's, as SUMO computes it
    params = default_params(model, TIME_GAP, SPEED, desired_speed_mps=LANE_SPEED)
    with _plant(model, spacing=TG_SPACING, params=params) as plant:
        state = plant.reset()
        np.testing.assert_allclose(state.spacing, TG_SPACING, atol=1e-6)
        assert plant.backend.api.vehicle.getMinGap(plant.ids[1]) == pytest.approx(2.0)
        np.testing.assert_allclose(plant.follow_speeds(state), SPEED, atol=2e-3)


@pytest.mark.parametrize("model", ["krauss", "cacc"])
def test_time_gap_followers_settle_on_the_policy(model):
    # tau = h: 60 s driven by the model's own speeds (through the lag inversion) stay at 25 m
    params = default_params(model, TIME_GAP, SPEED, desired_speed_mps=LANE_SPEED)
    with _plant(model, spacing=TG_SPACING, params=params) as plant:
        spacing = _drive(plant, 60.0)
        assert plant.counters.collisions == 0
    np.testing.assert_allclose(spacing[-1], TG_SPACING, atol=0.05)


def test_cacc_uses_tau_cacc_to_acc_behind_the_leader_only():
    params = default_params("cacc", CONSTANT, SPEED, overrides={"tauCACCToACC": 1.0})
    with _plant("cacc", params=params) as plant:
        follow = plant.follow_speeds(plant.reset())
    # f1 follows the (Krauss) leader with the ACC law and wants 22.5 m: it slows down; f2..f4
    # follow CACC vehicles with the CACC law (tau) and are at their 20 m
    assert follow[0] < SPEED - 0.01
    np.testing.assert_allclose(follow[1:], SPEED, atol=2e-3)


@pytest.mark.parametrize("model", ["krauss", "idm"])
@pytest.mark.parametrize("command", ["raw", "lag"])
def test_intercepted_followers_keep_the_reference_spacing(model, command):
    with _plant(model) as plant:
        spacing = _drive(plant, 60.0, command)
        api = plant.backend.api
        assert [api.vehicle.getTypeID(v) for v in plant.ids] == ["cav"] + [
            f"perl_{MODELS[model]}"
        ] * N
        assert all(api.vehicle.getSpeedMode(v) == SPEED_MODE for v in plant.ids)
        tau = float(plant.run.follower_model_params[0][1])
        assert api.vehicle.getTau(plant.ids[1]) == pytest.approx(tau)
        assert api.vehicletype.getTau("cav") == 1.0  # the leader's type is untouched
        vtype_file = plant.launch.vtype_file
        assert vtype_file.is_file()
        assert f'carFollowModel="{MODELS[model]}"' in vtype_file.read_text()
        assert plant.counters.collisions == 0
    assert not vtype_file.exists()  # removed at close
    np.testing.assert_allclose(spacing, SPACING, atol=1.0)
    np.testing.assert_allclose(spacing[-1], SPACING, atol=0.05)


@pytest.mark.parametrize("model", ["krauss", "idm"])
def test_intercepted_followers_close_up_to_the_reference(model):
    with _plant(model, spacing=24.0) as plant:  # inserted 4 m too far apart
        spacing = _drive(plant, 60.0)
        assert plant.counters.collisions == 0
    assert spacing[0, 0] == pytest.approx(24.0)
    np.testing.assert_allclose(spacing[-1], SPACING, atol=0.1)


@pytest.mark.parametrize("model", ["acc", "cacc"])
@pytest.mark.parametrize("native", [False, True])
def test_acc_cacc_follow_scenario_2_without_collision(model, native):
    # scenario 2 is over at 15 s; ACC's gap-closing law (gains 0.04 1/s^2, 0.8 1/s) takes about
    # a minute to close the last 2 m the braking opened
    with _plant(model, phases=S2, native=native, duration=90.0) as plant:
        assert plant.native_followers == native
        spacing = _drive(plant, 90.0)
        assert plant.counters.collisions == 0 and plant.counters.emergency_brakes == 0
        if model == "cacc" and native:  # f2..f4 follow CACC vehicles: a CACC law
            modes = {
                plant.backend.api.vehicle.getParameter(v, "caccVehicleMode") for v in plant.ids[2:]
            }
            assert modes <= {"CACC_GAP", "CACC_GAP_CL", "CACC_CA"}
    assert spacing.min() > 8.0
    np.testing.assert_allclose(spacing[-1], SPACING, atol=1.0)


def test_native_followers_ignore_commands_and_match_intercepted():
    with _plant("krauss", phases=S2, native=True, duration=40.0) as plant:
        state = plant.reset()
        assert plant.follow_speeds(state) is None
        api = plant.backend.api
        assert [api.vehicle.getSpeedMode(v) == SPEED_MODE for v in plant.ids] == [True] + [
            False
        ] * N  # the scripted leader is commanded, the followers not
        state = plant.step(np.zeros(N))  # ignored
        np.testing.assert_allclose(state.v, SPEED, atol=1e-3)  # Krauss at its reference
        np.testing.assert_allclose(state.a, [api.vehicle.getAcceleration(v) for v in plant.ids[1:]])
    with _plant("krauss", phases=S2, native=True, duration=40.0) as plant:
        native = _drive(plant, 40.0)
    with _plant("krauss", phases=S2, native=False, duration=40.0) as plant:
        intercepted = _drive(plant, 40.0)
    # the lag-inverted command reproduces SUMO's own Krauss up to the one-step delay
    assert np.abs(native - intercepted).max() < 0.5
    assert native.min() == pytest.approx(intercepted.min(), abs=0.1)


def test_additional_files_are_merged_and_take_over_switches_types(tmp_path):
    (tmp_path / "extra.add.xml").write_text('<additional><vType id="extra"/></additional>')
    (tmp_path / "take.rou.xml").write_text(
        '<routes>\n  <vType id="cav" length="5" minGap="2.5" sigma="0" accel="3" decel="5"/>\n'
        '  <route id="platoon_route" edges="road"/>\n'
        + "".join(
            f'  <vehicle id="v{j}" type="cav" route="platoon_route" depart="{2 * j}" '
            f'departSpeed="15"/>\n'
            for j in range(N + 1)
        )
        + "</routes>\n"
    )
    cfg = tmp_path / "take.sumocfg"
    cfg.write_text(
        f'<configuration><input><net-file value="{STRAIGHT_NET}"/>'
        f'<route-files value="take.rou.xml"/>'
        f'<additional-files value="extra.add.xml"/></input></configuration>'
    )
    ids = tuple(f"v{j}" for j in range(1, N + 1))
    with _plant("sumo:idm", sumocfg=cfg, leader="v0", followers=ids, gap_tolerance_m=1e3) as plant:
        state = plant.reset()
        args = plant.launch.sumo_args()
        files = args[args.index("--additional-files") + 1].split(",")
        assert files == [str(tmp_path / "extra.add.xml"), str(plant.launch.vtype_file)]
        api = plant.backend.api
        assert {"extra", "perl_IDM", "cav"} <= set(api.vehicletype.getIDList())
        assert [api.vehicle.getTypeID(v) for v in plant.ids] == ["cav"] + ["perl_IDM"] * N
        assert api.vehicletype.getLength("perl_IDM") == 5.0
        assert plant.follow_speeds(state).shape == (N,)
    with _plant("krauss", extra_args=("-a", str(tmp_path / "extra.add.xml"))) as plant:
        plant.reset()
        args = plant.launch.sumo_args()
        assert args.count("-a") == 1 and "--additional-files" not in args
        assert (
            args[args.index("-a") + 1] == f"{tmp_path / 'extra.add.xml'},{plant.launch.vtype_file}"
        )
        assert "extra" in plant.backend.api.vehicletype.getIDList()
