"""The one reader of SUMO's files: option synonyms and gzipped inputs reach the plant, baselines."""

import dataclasses
import gzip
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import libsumo  # noqa: F401 (SUMO is a hard dependency: fail, not skip)
import pytest
import sumolib

import perl_sumo.experiments.runner as runner
from perl_sumo.control.mpc import PlatoonMPC
from perl_sumo.scenario.loader import load_config
from perl_sumo.scenario.schema import ERROR_PRESETS
from perl_sumo.scenario.sumo_block import SumoScenario
from perl_sumo.sim.sumo.check import check_sumo_scenario
from perl_sumo.sim.sumo.command import SumoRun
from perl_sumo.sim.sumo.files import (
    OPTION_NAMES,
    defines_traffic,
    find_vtype,
    read_sumocfg,
)
from perl_sumo.sim.sumo.plant import SumoPlant
from perl_sumo.sim.sumo.setup import baseline_options

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data" / "user_corridor"
STRAIGHT = ROOT / "sumo_scenarios" / "straight" / "straight.sumocfg"

# the route file's vType 'cav', changed so that each attribute differs from SUMO's defaults
# (length 5, minGap 2.5, accel 2.6, decel 4.5, maxSpeed 55.55, color yellow)
CAV = (
    '<vType id="cav" vClass="passenger" length="4.40" minGap="2.20" accel="2.10" decel="3.30" '
    'maxSpeed="33.00" sigma="0" color="1,0,0"/>'
)
SYNONYM_CFG = """<configuration>
    <input>
        <net value="uc.net.xml"/>
        <r value="uc.rou.xml.gz"/>
    </input>
    <time>
        <b value="0"/>
        <e value="100"/>
    </time>
</configuration>
"""


@pytest.fixture(scope="module")
def synonyms(tmp_path_factory):
    """tests/data/user_corridor with its network built, its route file gzipped as
    ``uc.rou.xml.gz`` (vType ``cav`` as in :data:`CAV`) and a configuration ``syn.sumocfg``
    that names its files with SUMO's synonyms ``net``, ``r``, ``b``, ``e``."""
    folder = tmp_path_factory.mktemp("synonyms").resolve()
    for src in DATA.iterdir():
        shutil.copy(src, folder / src.name)
    cmd = [sumolib.checkBinary("netconvert"), "-n", "uc.nod.xml", "-e", "uc.edg.xml"]
    cmd += ["-x", "uc.con.xml", "--no-turnarounds", "true", "-o", "uc.net.xml"]
    cmd += ["--xml-validation", "never"]
    subprocess.run(cmd, cwd=folder, check=True, capture_output=True, timeout=60)
    text = (folder / "uc.rou.xml").read_text()
    start = text.index('<vType id="cav"')
    text = text[:start] + CAV + text[text.index("/>", start) + 2 :]
    with gzip.open(folder / "uc.rou.xml.gz", "wt") as fh:
        fh.write(text)
    (folder / "syn.sumocfg").write_text(SYNONYM_CFG)
    return folder


def _scenario(folder, **sumo):
    base = load_config(ROOT / "scenarios.yaml").scenario("paper-s1")
    block = SumoScenario(sumocfg=str(folder / "syn.sumocfg"), route="main", **sumo)
    return dataclasses.replace(base, name="syn", duration_s=2.0, sumo=block)


def test_sumo_reads_every_spelling_as_its_long_name(tmp_path):
    """Each spelling of OPTION_NAMES in a ``.sumocfg`` is read as SUMO itself reads it (SUMO's
    ``--save-configuration`` writes the long name and the resolved value)."""
    values = {"net-file": "x.net.xml", "route-files": "x.rou.xml", "additional-files": "x.add.xml"}
    values |= {"begin": "5", "end": "50"}
    fields = {
        "net-file": "net",
        "route-files": "route_files",
        "additional-files": "additional_files",
    }
    fields |= {"begin": "begin_s", "end": "end_s"}
    for spelling, name in OPTION_NAMES.items():
        cfg, saved = tmp_path / "in.sumocfg", tmp_path / "out.sumocfg"
        cfg.write_text(f'<configuration><{spelling} value="{values[name]}"/></configuration>')
        cmd = [sumolib.checkBinary("sumo"), "-c", str(cfg), "--save-configuration", str(saved)]
        subprocess.run(cmd, check=True, capture_output=True, timeout=60)
        written = {e.tag: e.get("value") for e in ET.parse(saved).getroot().iter()}
        ours = getattr(read_sumocfg(cfg), fields[name])
        if name in ("begin", "end"):
            assert ours == float(written[name]), spelling
        else:
            assert Path(written[name]) == tmp_path / values[name], spelling
            assert ours in (tmp_path / values[name], (tmp_path / values[name],)), spelling


def test_synonyms_and_gzip_are_read(synonyms):
    config = read_sumocfg(synonyms / "syn.sumocfg")
    assert config.net == synonyms / "uc.net.xml"
    assert config.route_files == (synonyms / "uc.rou.xml.gz",)
    assert (config.begin_s, config.end_s) == (0.0, 100.0)
    assert defines_traffic(config)  # the gzipped file's flows and vehicles
    cav = find_vtype(config, "cav")
    assert cav == dict(ET.fromstring(CAV).attrib)
    assert find_vtype(config, "nope") is None
    assert not defines_traffic(read_sumocfg(STRAIGHT))  # the empty straight road


def test_synonym_cfg_with_gzipped_routes_reaches_the_mpc(synonyms):
    scenario = _scenario(synonyms, depart_s=20.0)
    check_sumo_scenario(scenario.sumo, synonyms, scenario.followers, "syn.sumo", 90.0)
    built = []

    def spy(*args, **kwargs):
        built.append(kwargs.get("cutin_rows"))
        return PlatoonMPC(*args, **kwargs)

    plant = SumoPlant.from_scenario(scenario, synonyms)
    assert plant.capabilities.traffic
    result = runner.run(
        scenario, "mpc", ERROR_PRESETS["none"], seed=0, plant=plant, mpc_factory=spy
    )
    assert result.status == "ok"  # SUMO accepted the configuration and ran it
    assert built == [True]  # the MPC has its cut-in rows


def test_baseline_vtype_keeps_the_gzipped_route_files_attributes(synonyms):
    # the platoon's length as its vType's (else each vehicle gets its own copy of the type)
    scenario = dataclasses.replace(_scenario(synonyms, depart_s=20.0), vehicle_length_m=4.4)
    run = SumoRun(**baseline_options(scenario, "sumo:idm"))
    with SumoPlant.from_scenario(scenario, synonyms, run) as plant:
        plant.reset()
        vt = plant.backend.api.vehicletype
        assert plant.backend.api.vehicle.getTypeID("f1") == "perl_IDM"
        got = (
            vt.getLength("perl_IDM"),
            vt.getMinGap("perl_IDM"),
            vt.getAccel("perl_IDM"),
            vt.getDecel("perl_IDM"),
            vt.getMaxSpeed("perl_IDM"),
            vt.getColor("perl_IDM"),
        )
        assert got == (4.4, 2.2, 2.1, 3.3, 33.0, (255, 0, 0, 255))
