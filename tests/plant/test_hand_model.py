"""The generated hand against the public figures, recomputed independently with numpy."""
import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from plant import allegro_figures as fig
from plant.hand_model import HandIndexing, add_hand, hand_sdf, joint_table


def rpy_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def axis_angle(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def numpy_fk(q):
    """World (= hand_root) pose of every link from the figures table, URDF conventions."""
    poses = {"hand_root": np.eye(4)}
    names = list(fig.JOINT_NAMES)
    for joint in fig.JOINTS:
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(*joint.rpy)
        T[:3, 3] = joint.xyz
        if joint.revolute:
            R = np.eye(4)
            R[:3, :3] = axis_angle(joint.axis, q[names.index(joint.name)])
            T = T @ R
        poses[joint.child] = poses[joint.parent] @ T
    return poses


@pytest.fixture(scope="module")
def hand():
    plant = MultibodyPlant(0.0)
    model = add_hand(plant)
    plant.Finalize()
    return plant, model, HandIndexing(plant, model)


def test_fingertips_match_the_figures_within_a_tenth_of_a_millimetre(hand):
    plant, model, idx = hand
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    configurations = [np.zeros(16), idx.lower, idx.upper] + [rng.uniform(idx.lower, idx.upper) for _ in range(7)]
    for q in configurations:
        x = np.zeros(plant.num_positions())
        x[idx.q_index] = q
        plant.SetPositions(context, x)
        expected = numpy_fk(q)
        for tip in fig.FINGERTIP_LINKS:
            p_drake = plant.GetBodyByName(tip).EvalPoseInWorld(context).translation()
            assert np.linalg.norm(p_drake - expected[tip][:3, 3]) < 1e-4, (tip, q)


def test_straight_index_tip_is_where_the_figures_put_it(hand):
    tip = numpy_fk(np.zeros(16))["link_3_tip"][:3, 3]
    # 0.095 palm + 0.0164 + 0.054 + 0.0384 + 0.0267 along a finger tilted by 5 degrees about x
    assert tip[2] == pytest.approx(0.095 - 0.001542 + 0.1355 * np.cos(0.08726646255), abs=1e-6)


def test_joint_limits_masses_and_effort_come_from_the_figures(hand):
    plant, model, idx = hand
    for i, joint in enumerate(fig.REVOLUTE_JOINTS):
        assert idx.lower[i] == joint.lower and idx.upper[i] == joint.upper
        actuator = plant.GetJointActuatorByName(joint.name, model)
        assert actuator.effort_limit() == pytest.approx(0.7)
        assert plant.GetJointByName(joint.name, model).default_damping() == pytest.approx(0.015)
    for link in fig.LINKS:
        assert plant.GetBodyByName(link.name).default_mass() == pytest.approx(link.mass)
    assert [j["name"] for j in joint_table()] == list(fig.JOINT_NAMES)


def test_model_is_self_contained():
    assert "package://" not in hand_sdf() and "file://" not in hand_sdf()


def test_exported_sdf_is_the_same_hand(tmp_path):
    """hand_sdf() parsed by Drake's parser gives the same fingertip positions as add_hand().
    Runs in a child process without DRAKE_ALLOW_NETWORK: Drake's default package map declares
    a remote package, which its parser refuses when networking is disabled (nothing is fetched)."""
    import os
    import subprocess
    import sys

    script = tmp_path / "parse.py"
    script.write_text(
        "import numpy as np\n"
        "from pydrake.multibody.parsing import Parser\n"
        "from pydrake.multibody.plant import MultibodyPlant\n"
        "from plant.hand_model import hand_sdf\n"
        "p = MultibodyPlant(0.0); Parser(p).AddModelsFromString(hand_sdf(), 'sdf')\n"
        "p.WeldFrames(p.world_frame(), p.GetFrameByName('hand_root')); p.Finalize()\n"
        "c = p.CreateDefaultContext(); p.SetPositions(c, np.linspace(0.1, 0.4, 16))\n"
        "print(' '.join(f'{v:.9f}' for n in ('link_3_tip', 'link_15_tip') for v in p.GetBodyByName(n).EvalPoseInWorld(c).translation()))\n")
    env = {k: v for k, v in os.environ.items() if k != "DRAKE_ALLOW_NETWORK"}
    out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, check=True)
    parsed = np.array(out.stdout.split(), float)
    plant = MultibodyPlant(0.0)
    add_hand(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    idx = HandIndexing(plant, plant.GetModelInstanceByName("allegro_hand_right"))
    q = np.zeros(16)
    q[idx.q_index] = np.linspace(0.1, 0.4, 16)
    plant.SetPositions(context, q)
    built = np.concatenate([plant.GetBodyByName(n).EvalPoseInWorld(context).translation()
                            for n in ("link_3_tip", "link_15_tip")])
    np.testing.assert_allclose(parsed, built, atol=1e-7)
