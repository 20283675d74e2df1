"""Robot model (URDF, forward kinematics) and the self-filter."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import InputError
from artimodel.vision import RobotModel, RobotPose, SelfFilterParams, robot_point_mask


@pytest.fixture(scope="module")
def kuka():
    return RobotModel.from_urdf("kuka_iiwa/model.urdf")


def test_parses_the_iiwa(kuka):
    assert kuka.n_dof == 7
    assert kuka.joint_names == [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
    assert set(kuka.link_points) == {f"lbr_iiwa_link_{i}" for i in range(8)}
    # at q = 0 the arm stands straight up: link 7's frame sits at the sum of the joint offsets
    T = kuka.link_transforms(np.zeros(7))
    assert np.allclose(
        T["lbr_iiwa_link_7"][:3, 3],
        [0, 0, 0.1575 + 0.2025 + 0.2045 + 0.2155 + 0.1845 + 0.2155 + 0.081],
        atol=1e-9,
    )


def test_forward_kinematics_matches_pybullet(kuka):
    pb = pytest.importorskip("pybullet")
    import pybullet_data

    cid = pb.connect(pb.DIRECT)
    try:
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
        base = np.array([0.3, -0.2, 0.1])
        body = pb.loadURDF(
            "kuka_iiwa/model.urdf", base.tolist(), useFixedBase=True, physicsClientId=cid
        )
        rng = np.random.default_rng(0)
        T_base = np.eye(4)
        T_base[:3, 3] = base
        for _ in range(3):
            q = rng.uniform(-1.5, 1.5, 7)
            for j in range(7):
                pb.resetJointState(body, j, q[j], physicsClientId=cid)
            T = kuka.link_transforms(q, T_base)
            for j in range(7):
                st = pb.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=cid)
                name = pb.getJointInfo(body, j, physicsClientId=cid)[12].decode()
                R = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
                assert np.allclose(T[name][:3, 3], st[4], atol=1e-6), name
                assert np.allclose(T[name][:3, :3], R, atol=1e-6), name
    finally:
        pb.disconnect(cid)


@pytest.fixture(scope="module")
def fine():
    """Reference surface: a 2.5 mm sampling of the same meshes (ground truth of distances)."""
    return RobotModel.from_urdf("kuka_iiwa/model.urdf", sample_spacing=0.0025)


def test_surface_samples_cover_the_meshes(kuka, fine):
    """Every point of the surface lies within 0.6 spacing of a sample (no gaps) and each
    sample's normal is the face normal (unit, across the local surface)."""
    from scipy.spatial import cKDTree

    q = np.zeros(7)
    ref = fine.surface_points(q)
    d, _ = cKDTree(kuka.surface_points(q)).query(ref)
    assert np.percentile(d, 99.9) <= 0.6 * kuka.sample_spacing
    for name, n in kuka.link_normals.items():
        assert n.shape == kuka.link_points[name].shape
        assert np.allclose(np.linalg.norm(n, axis=1), 1.0)


def test_self_filter_isotropic_without_view_point(kuka, fine):
    """No camera position: a margin_m (1 cm) ball around the surface."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(1)
    q = np.array([0.3, 0.5, -0.2, -1.2, 0.1, 0.8, 0.0])
    pose = RobotPose(kuka, q)
    ref = fine.surface_points(q)
    robot_pts = ref[rng.choice(len(ref), 3000, replace=False)] + rng.normal(0, 0.003, (3000, 3))
    far = ref[rng.choice(len(ref), 6000, replace=False)]
    off = far + 0.03 * rng.normal(size=far.shape)
    d, _ = cKDTree(ref).query(off)
    off = off[d > 0.015]  # 1.5 margins off the true surface: kept
    mask = robot_point_mask(np.vstack([robot_pts, off]), pose)
    assert mask[:3000].mean() >= 0.99  # N(0, 3 mm) per axis: the 1 cm margin is 3.3 sigma
    assert mask[3000:].mean() <= 0.01


def test_self_filter_follows_the_sensor_noise(kuka, fine):
    """With the camera position the padding is the depth sensor's error ellipsoid: large along
    the ray (3 sigma_z), a pixel across it. Robot points with Kinect axial noise are removed;
    points 1 cm beside the arm's silhouette (surface normal across the ray; ~2 lateral
    tolerances at 2 m) are kept, although an isotropic margin covering the same axial noise
    would take them."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(2)
    q = np.array([0.3, 0.5, -0.2, -1.2, 0.1, 0.8, 0.0])
    pose = RobotPose(kuka, q)
    cam = np.array([1.8, -0.9, 1.1])
    params = SelfFilterParams()
    # robot surface samples, Kinect axial noise along the ray
    surf = kuka.surface_points(q)
    Ts = kuka.link_transforms(q)
    nrm = np.vstack([kuka.link_normals[n] @ Ts[n][:3, :3].T for n in kuka.link_points])
    pick = rng.choice(len(surf), 4000, replace=False)
    p, n = surf[pick], nrm[pick]
    ray = p - cam
    z = np.linalg.norm(ray, axis=1)
    ray /= z[:, None]
    sigma = params.sigma_z[0] + params.sigma_z[1] * (z - params.sigma_z[2]) ** 2
    noisy = p + (rng.normal(size=len(p)) * sigma)[:, None] * ray
    got = robot_point_mask(noisy, pose, view_point=cam)
    assert got.mean() >= 0.99
    # beside the silhouette: 1 cm along a normal that is across the ray, off the true surface
    grazing = np.abs(np.einsum("ij,ij->i", n, ray)) < 0.15
    ref = fine.surface_points(q)
    side = np.vstack([p[grazing] + 0.01 * n[grazing], p[grazing] - 0.01 * n[grazing]])
    d, _ = cKDTree(ref).query(side)
    side = side[d >= 0.0095]
    assert len(side) >= 100
    kept = ~robot_point_mask(side, pose, view_point=cam)
    assert kept.mean() >= 0.9
    iso = ~robot_point_mask(side, pose, SelfFilterParams(margin_m=0.015))
    assert iso.mean() <= 0.05  # an isotropic pad as wide as 3 sigma_z at 2 m eats them


def _silhouette_plate(kuka, q, cam, rng, params):
    """A plate facing the camera that touches link 4 at its silhouette (as the grasped holder
    touches link 7), Kinect axial noise; and its points' distance from the touching line."""
    Ts = kuka.link_transforms(q)
    name = "lbr_iiwa_link_4"
    S = kuka.link_points[name] @ Ts[name][:3, :3].T + Ts[name][:3, 3]
    N = kuka.link_normals[name] @ Ts[name][:3, :3].T
    U = (S - cam) / np.linalg.norm(S - cam, axis=1)[:, None]
    grazing = np.flatnonzero(np.abs(np.einsum("ij,ij->i", N, U)) < 0.05)
    cen = S.mean(axis=0)
    i = grazing[np.argmax(np.linalg.norm(S[grazing] - cen, axis=1))]
    s, u = S[i], U[i]
    n = N[i] * np.sign(N[i] @ (s - cen))  # outward, across the ray
    n = n - (n @ u) * u
    n /= np.linalg.norm(n)
    t = np.cross(u, n)
    al, be = np.meshgrid(np.arange(0.0015, 0.06, 0.0025), np.arange(-0.03, 0.03, 0.0025))
    al, be = al.reshape(-1), be.reshape(-1)
    plate = s + al[:, None] * n + be[:, None] * t
    z = np.linalg.norm(plate - cam, axis=1)
    sigma = params.sigma_z[0] + params.sigma_z[1] * (z - params.sigma_z[2]) ** 2
    plate += (rng.normal(size=len(z)) * sigma)[:, None] * (plate - cam) / z[:, None]
    return plate, al


def test_self_filter_gives_the_touching_object_its_surface(kuka):
    """Two hypotheses for a padded point with kept neighbours: a plate touching the arm's
    silhouette keeps its points beyond the contact row (1.5 mm off the arm), although half of
    those 4 mm off lie within the robot's padding (laterally 1 px + e = 5 mm at 2 m) and are
    removed when tested without their plate; the arm stays removed."""
    rng = np.random.default_rng(3)
    q = np.array([0.3, 0.5, -0.2, -1.2, 0.1, 0.8, 0.0])
    pose = RobotPose(kuka, q)
    cam = np.array([1.8, -0.9, 1.1])
    params = SelfFilterParams()
    plate, off = _silhouette_plate(kuka, q, cam, rng, params)
    surf = kuka.surface_points(q)
    p = surf[rng.choice(len(surf), 4000, replace=False)]
    z = np.linalg.norm(p - cam, axis=1)
    sigma = params.sigma_z[0] + params.sigma_z[1] * (z - params.sigma_z[2]) ** 2
    robot_pts = p + (rng.normal(size=len(p)) * sigma)[:, None] * (p - cam) / z[:, None]
    m = robot_point_mask(np.vstack([robot_pts, plate]), pose, view_point=cam)
    assert m[:4000].mean() >= 0.99
    lost = m[4000:]
    assert lost[off > 0.003].mean() <= 0.01  # beyond the contact row: kept
    row = off == off[off > 0.003].min()  # 4 mm off the arm
    assert lost[row].mean() <= 0.1
    # tested on its own (no plate around it), or with the hypothesis off, that row is half
    # within the robot's padding
    assert robot_point_mask(plate[row], pose, view_point=cam).mean() >= 0.4
    off_params = SelfFilterParams(object_radius_m=0.0)
    pad_only = robot_point_mask(np.vstack([robot_pts, plate]), pose, off_params, view_point=cam)
    assert pad_only[4000:][row].mean() >= 0.4
    # the isotropic fallback has no noise model to weigh the hypotheses: the padding decides
    assert robot_point_mask(plate[row], pose).mean() >= 0.9


@pytest.fixture(scope="module")
def grasp_frames():
    """Simulated Kinect frames with the arm grasping the object's handle (labels from the
    simulator's mask): phone_arm at the grasp onset (both joints at 0, the holder against
    link 7) and opened, two noise seeds each; car_door, drawer and tap at their onset."""
    pytest.importorskip("pybullet")
    from artimodel.geometry import points_from_depth

    try:
        from artimodel.sim import render_frame
    except Exception as exc:  # someone else's module
        pytest.skip(f"simulator not importable: {exc}")
    cases = [("phone_arm", s, seed) for s in ([0.0, 0.0], [0.6, 0.2]) for seed in (0, 1)]
    cases += [(name, [0.0], 0) for name in ("car_door", "drawer", "tap")]
    out = []
    for name, states, seed in cases:
        try:
            depth, intr, T, mask, q = render_frame(name, states, seed=seed)
        except Exception as exc:
            pytest.skip(f"simulator could not render {name}: {exc}")
        pts, pix = points_from_depth(depth, intr, T)
        out.append((name, states, seed, pts, mask[pix[:, 0], pix[:, 1]], q, T[:3, 3]))
    return out


def test_self_filter_on_simulated_grasp(grasp_frames, kuka):
    """Against the simulator's mask: >= 99 % of the arm removed and at most 1 % of the object
    lost, at the grasp onset too (phone_arm: the holder against link 7, ~0.7 % of its visible
    surface within 4 mm of the arm; 1.5 % lost to the padding alone, 0.4-0.6 % with the
    object hypothesis, measured for issue 3). The isotropic fallback (no camera position, no
    object hypothesis) loses more, never less."""
    for name, states, seed, pts, labels, q, cam in grasp_frames:
        pose = RobotPose(kuka, q)
        m = robot_point_mask(pts, pose, view_point=cam)
        robot, obj = labels == 1, labels >= 10
        assert m[robot].mean() >= 0.99, (name, states, seed)
        lost = m[obj].mean()
        assert lost <= 0.01, (name, states, seed, lost)
        iso = robot_point_mask(pts, pose)
        assert iso[robot].mean() >= 0.99, (name, states, seed)
        assert iso[obj].mean() >= lost - 1e-3, (name, states, seed)


def test_bad_robot_input(kuka):
    with pytest.raises(InputError, match="7 finite joint positions"):
        kuka.link_transforms(np.zeros(6))
    with pytest.raises(InputError, match="not found"):
        RobotModel.from_urdf("no/such/robot.urdf")
    with pytest.raises(InputError, match="7 joint positions"):
        RobotPose(kuka, np.zeros(3))
    with pytest.raises(InputError, match="positive self-filter margin"):
        SelfFilterParams(margin_m=0.0)
    with pytest.raises(InputError, match="non-negative self-filter lateral_px"):
        SelfFilterParams(lateral_px=-1.0)
    with pytest.raises(InputError, match="non-negative self-filter object_radius_m"):
        SelfFilterParams(object_radius_m=-0.01)
    with pytest.raises(InputError, match="view_point as 3 finite"):
        robot_point_mask(np.zeros((4, 3)), RobotPose(kuka, np.zeros(7)), view_point=[0.0, 1.0])
