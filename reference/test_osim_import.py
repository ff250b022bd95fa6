"""`massmuscle osim MODEL.osim` against OpenSim 4.6 reading the same file.

The models are written in the test with OpenSim's own API (the
opensim-models repository has no licence file, so its models are not
copied here): muscles of the three supported classes with non-default
properties and curve objects, one pennated, beside a non-muscle actuator.
With $MASSMUSCLE_OSIM_MODELS naming a folder holding Rajagopal2016.osim,
gait2392_thelen2003muscle.osim and arm26.osim (from
github.com/opensim-org/opensim-models, Models/...), every muscle of those
is compared as well; without it that test is skipped, saying so.
The binary is $MASSMUSCLE_BIN, or target/release/massmuscle.
"""

import json
import re
import os
import pathlib
import subprocess

import pytest

from opensim_setup import osim  # noqa: E402  (skips the module where OpenSim cannot run)

ROOT = pathlib.Path(__file__).resolve().parent.parent
BIN = os.environ.get("MASSMUSCLE_BIN", str(ROOT / "target" / "release" / "massmuscle"))
HILL = ["max_isometric_force", "optimal_fiber_length", "tendon_slack_length",
        "pennation_angle_at_optimal", "max_contraction_velocity"]


def run(*args):
    return subprocess.run([BIN, "osim", *map(str, args)], capture_output=True, text=True)


def listing(path, *extra):
    out = run(path, "--json", *extra)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def toy_model(path):
    model = osim.Model()
    model.setName("toy")
    body = osim.Body("b", 1.0, osim.Vec3(0), osim.Inertia(1))
    joint = osim.SliderJoint("slider", model.getGround(), body)
    model.addBody(body)
    model.addJoint(joint)

    def attach(m):
        m.addNewPathPoint("o", model.getGround(), osim.Vec3(0))
        m.addNewPathPoint("i", body, osim.Vec3(0.3, 0, 0))
        model.addForce(m)

    mil = osim.Millard2012EquilibriumMuscle("mil", 1234.5, 0.0765, 0.21, 0.31)
    mil.set_max_contraction_velocity(8.5)
    mil.set_ActiveForceLengthCurve(osim.ActiveForceLengthCurve(0.5, 0.8, 1.6, 0.5, 0.05))
    mil.set_ForceVelocityCurve(osim.ForceVelocityCurve(0.1, 0.3, 4.0, 0.05, 0.2, 1.6, 0.3, 0.7))
    mil.set_FiberForceLengthCurve(osim.FiberForceLengthCurve(-0.1, 0.5, 0.5, 5.0, 0.3))
    mil.set_TendonForceLengthCurve(osim.TendonForceLengthCurve(0.06, 30.0, 0.5, 0.8))
    attach(mil)
    th = osim.Thelen2003Muscle("thel", 798.52, 0.134, 0.143, 0.2094)
    th.set_FmaxTendonStrain(0.033)
    th.set_Af(0.3)
    th.set_Flen(1.8)
    th.set_activation_time_constant(0.01)
    attach(th)
    dg = osim.DeGrooteFregly2016Muscle()
    dg.setName("dg")
    dg.set_max_isometric_force(500.0)
    dg.set_optimal_fiber_length(0.05)
    dg.set_tendon_slack_length(0.3)
    dg.set_tendon_strain_at_one_norm_force(0.06)
    dg.set_active_force_width_scale(1.3)
    attach(dg)
    act = osim.CoordinateActuator("slider_coord_0")
    act.setName("reserve")
    model.addForce(act)
    model.finalizeConnections()
    model.printToXML(str(path))
    return path


def compare_with_opensim(path, ours, rho, sigma):
    model = osim.Model(str(path))
    muscles = model.getMuscles()
    assert len(ours["muscles"]) == muscles.getSize()
    for i in range(muscles.getSize()):
        m = muscles.get(i)
        o = ours["muscles"][i]
        assert (o["name"], o["class"]) == (m.getName(), m.getConcreteClassName())
        theirs = [m.getMaxIsometricForce(), m.getOptimalFiberLength(), m.getTendonSlackLength(),
                  m.getPennationAngleAtOptimalFiberLength(), m.getMaxContractionVelocity()]
        assert [o[k] for k in HILL] == theirs, m.getName()
        f0, lopt = theirs[0], theirs[1]
        assert o["mass_kg"] == pytest.approx(rho * f0 * lopt / sigma, rel=1e-15)
    return model


def test_toy_model_matches_opensims_reading(tmp_path):
    path = toy_model(tmp_path / "toy.osim")
    ours = listing(path, "--density", 1000, "--max-stress", 300e3)
    assert ours["model"] == "toy"
    assert [m["name"] for m in ours["muscles"]] == ["mil", "thel", "dg"]
    model = compare_with_opensim(path, ours, 1000.0, 300e3)
    mil = osim.Millard2012EquilibriumMuscle.safeDownCast(model.getMuscles().get("mil"))
    curves = ours["muscles"][0]["curves"]
    afl = mil.getActiveForceLengthCurve()
    assert curves["ActiveForceLengthCurve"]["shallow_ascending_slope"] == afl.getShallowAscendingSlope() == 0.5
    assert curves["TendonForceLengthCurve"]["norm_force_at_toe_end"] == 0.5
    # OpenSim's damped Millard model (fiber_damping 0.1 by default) zeroes
    # the active curve's minimum and the slopes at vmax when it builds the
    # muscle: the listing gives the values in use, as OpenSim's getters.
    fv = mil.getForceVelocityCurve()
    assert curves["ActiveForceLengthCurve"]["minimum_value"] == afl.getMinValue() == 0.0
    assert curves["ForceVelocityCurve"]["concentric_slope_at_vmax"] == fv.getConcentricSlopeAtVmax() == 0.0
    assert curves["ForceVelocityCurve"]["eccentric_slope_at_vmax"] == fv.getEccentricSlopeAtVmax() == 0.0
    # OpenSim wrote the adjusted values; a file that gives the unadjusted
    # ones is read as OpenSim reads it.
    text = path.read_text()
    edited = re.sub(r"<minimum_value>0<", "<minimum_value>0.05<", text)
    assert edited != text
    path2 = path.with_name("edited.osim")
    path2.write_text(edited)
    again = listing(path2)
    model2 = osim.Model(str(path2))  # kept alive while its muscle is used
    mil2 = osim.Millard2012EquilibriumMuscle.safeDownCast(model2.getMuscles().get("mil"))
    assert again["muscles"][0]["curves"]["ActiveForceLengthCurve"]["minimum_value"] == mil2.getActiveForceLengthCurve().getMinValue() == 0.0
    assert again["muscles"][0]["adjusted"] == ["ActiveForceLengthCurve.minimum_value: 0.05 -> 0"]
    th = ours["muscles"][1]
    assert th["curves"]["muscle"]["Flen"] == 1.8 and th["activation_time_constant"] == 0.01
    assert ours["muscles"][2]["curves"]["muscle"]["active_force_width_scale"] == 1.3
    # The table lists the same muscles.
    table = run(path)
    assert table.returncode == 0 and all(n in table.stdout for n in ("mil", "thel", "dg"))


def test_bad_files_exit_2_naming_the_element(tmp_path):
    text = toy_model(tmp_path / "toy.osim").read_text()
    cases = {
        "malformed": (text[: len(text) // 2], "not well-formed XML"),
        "negative": (re.sub(r"<max_isometric_force>798\.5[0-9]*<", "<max_isometric_force>-798.52<", text),
                     "Thelen2003Muscle[name=thel]/max_isometric_force (line"),
        "empty": (re.sub(r"<optimal_fiber_length>0\.134[0-9]*<", "<optimal_fiber_length><", text), "missing value"),
        "unknown class": (text.replace("DeGrooteFregly2016Muscle", "RigidTendonMuscle"),
                          "RigidTendonMuscle is not supported"),
        "bad curve": (re.sub(r"<isometric_slope>4<", "<isometric_slope>0.5<", text),
                      "ForceVelocityCurve"),
    }
    for name, (body, expected) in cases.items():
        assert body != text, name
        p = tmp_path / f"{name.replace(' ', '_')}.osim"
        p.write_text(body)
        out = run(p)
        assert out.returncode == 2, (name, out.stdout, out.stderr)
        assert expected in out.stderr and str(p) in out.stderr, (name, out.stderr)
        assert out.stdout == "", name
    out = run(tmp_path / "absent.osim")
    assert out.returncode == 2 and "absent.osim" in out.stderr
    out = run(tmp_path / "toy.osim", "--density", -1)
    assert out.returncode == 2 and "density" in out.stderr


REAL = {"Rajagopal2016.osim": 80, "gait2392_thelen2003muscle.osim": 92, "arm26.osim": 6}


@pytest.mark.parametrize("name,count", REAL.items())
def test_real_models(name, count):
    folder = os.environ.get("MASSMUSCLE_OSIM_MODELS")
    if not folder:
        pytest.skip("set MASSMUSCLE_OSIM_MODELS to a folder with opensim-models' Rajagopal2016.osim, "
                    "gait2392_thelen2003muscle.osim and arm26.osim to compare them")
    path = pathlib.Path(folder) / name
    ours = listing(path)
    assert len(ours["muscles"]) == count
    compare_with_opensim(path, ours, ours["density_kg_m3"], ours["max_stress_pa"])
