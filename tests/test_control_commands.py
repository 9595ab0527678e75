"""``comanip gains``: the report against the library, the argument forms, the errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import comanip.cli as cli
from comanip.control import linearize, lqr
from comanip.data import penducobot_urdf
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf

PEND = str(penducobot_urdf())
Q1, R1 = "1,1e-11,1e-8,1e-1", "1e-9"


def gains_json(capsys, *argv):
    rc = cli.main(["gains", *argv, "--json"])
    out = capsys.readouterr().out
    assert rc == 0, out
    return json.loads(out)


def test_json_report_matches_the_library(capsys):
    rep = gains_json(capsys, PEND, "--at", "-45deg", "--Q", Q1, "--R", R1)
    arm = PlanarArm.from_urdf(penducobot_urdf())
    lin = linearize(arm, [math.radians(-45.0)])
    res = lqr(lin, [1, 1e-11, 1e-8, 1e-1], 1e-9)
    assert rep["state"] == ["theta", "phi", "theta_dot", "phi_dot"]
    assert rep["equilibrium"]["q_deg"] == pytest.approx({"theta": -45.0, "phi": 45.0})
    assert rep["equilibrium"]["stable"]
    np.testing.assert_allclose(rep["A"], lin.A, rtol=1e-14)
    np.testing.assert_allclose(rep["B"], lin.B, rtol=1e-14)
    np.testing.assert_allclose(rep["K"], res.K, rtol=1e-12)
    np.testing.assert_allclose(rep["K_lqr"], -np.array(rep["K"]), rtol=0)
    poles = np.array([complex(*p) for p in rep["closed_loop_poles"]])
    assert np.all(poles.real < 0)
    closed = np.linalg.eigvals(np.array(rep["A"]) + np.array(rep["B"]) @ np.array(rep["K"]))
    np.testing.assert_allclose(np.sort_complex(closed), np.sort_complex(poles), rtol=1e-6)
    assert rep["discrete"] is None and "U = U_d + K (x - x_d)" in rep["sign_convention"]


def test_angle_forms_and_discrete_design(capsys):
    a = gains_json(capsys, PEND, "--at=-0.7853981633974483", "--Q", Q1, "--R", R1, "--discrete", "1e-3")
    b = gains_json(capsys, PEND, "--at", "-45deg", "--Q", Q1, "--R", R1, "--discrete", "0.001")
    np.testing.assert_allclose(a["K"], b["K"], rtol=1e-9)
    assert a["discrete"]["dt"] == 1e-3
    z = np.array([complex(*p) for p in a["closed_loop_poles"]])
    assert np.all(np.abs(z) < 1.0)


def test_text_report(capsys):
    assert cli.main(["gains", PEND, "--at", "-45deg", "--Q", Q1, "--R", R1]) == 0
    out = capsys.readouterr().out
    for word in ("A =", "B =", "K =", "closed loop", "theta = -45°", "K_lqr"):
        assert word in out


def test_three_joint_arm(capsys, tmp_path):
    path = tmp_path / "arm3.urdf"
    path.write_text(planar_chain_urdf(3))
    rep = gains_json(capsys, str(path), "--at", "10deg,-20deg,30deg", "--Q", "100,100,100,1,1,1,1,1",
                     "--R", "1e-3,1e-3,1e-3")
    assert np.array(rep["K"]).shape == (3, 8)
    assert rep["equilibrium"]["q_deg"]["load_joint"] == pytest.approx(-20.0)  # φ = −Σθ: hanging straight down


@pytest.mark.parametrize("argv, message", [
    (["--at", "-45deg", "--Q", "1,2,3", "--R", "1"], "invalid Q"),
    (["--at", "abc", "--Q", Q1, "--R", R1], "invalid angle"),
    (["--at", "-45deg", "--Q", "1,x,1,1", "--R", R1], "invalid --Q"),
    (["--at", "-45deg", "--Q", Q1, "--R", R1, "--discrete", "0"], "invalid --discrete"),
    (["--at", "-45deg,3deg", "--Q", Q1, "--R", R1], "invalid q_active"),
])
def test_errors_are_one_line_with_exit_code_2(capsys, argv, message):
    assert cli.main(["gains", PEND, *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("comanip: error: ") and message in err
    assert "Traceback" not in err


def test_uncontrollable_point_is_an_error(capsys, tmp_path):
    path = tmp_path / "frictionless.urdf"
    path.write_text(penducobot_urdf().read_text().replace('damping="0.8"', 'damping="0"'))
    assert cli.main(["gains", str(path), "--at", "0deg", "--Q", Q1, "--R", R1]) == 2
    err = capsys.readouterr().err
    assert "not controllable" in err and "Remark 4.2" in err


# --------------------------------------------------------------------------- #
# values that start like a negative number (argparse's public syntax only)     #
# --------------------------------------------------------------------------- #
def test_negative_values_are_joined_to_their_option():
    opts = {"--at", "--handle-offset"}
    assert cli.join_negative_values(["g", "--at", "-45deg", "--json"], opts) == ["g", "--at=-45deg", "--json"]
    assert cli.join_negative_values(["--handle-off", "-0.1,0,0"], opts) == ["--handle-off=-0.1,0,0"]  # abbreviated
    assert cli.join_negative_values(["--at", "-x"], opts) == ["--at", "-x"]  # not number-like: an option
    assert cli.join_negative_values(["--Q", "-1"], opts) == ["--Q", "-1"]  # not declared
    assert cli.join_negative_values(["--", "--at", "-1"], opts) == ["--", "--at", "-1"]
    assert cli.join_negative_values(["--at=-1", "-.5"], opts) == ["--at=-1", "-.5"]


@pytest.mark.parametrize("at", [["--at", "-45deg"], ["--at=-45deg"], ["--a", "-45deg"],
                                ["--at", "-0.7853981633974483"]])
def test_negative_angles_in_every_form(capsys, at):
    rep = gains_json(capsys, PEND, *at, "--Q", Q1, "--R", R1)
    assert rep["equilibrium"]["q_deg"]["theta"] == pytest.approx(-45.0)


def test_negative_handle_offset_on_the_command_line(capsys):
    rc = cli.main(["gains", PEND, "--at", "-45deg", "--handle-offset", "-0.1,0,0", "--Q", Q1, "--R", R1, "--json"])
    assert rc == 0, capsys.readouterr()


def test_no_parser_private_is_patched():
    import comanip

    root = __import__("pathlib").Path(comanip.__file__).parent
    assert not [p for p in root.rglob("*.py") if "_negative_number_matcher" in p.read_text(encoding="utf-8")]
