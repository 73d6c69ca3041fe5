"""Collision geometry: dpik's distances (parry3d, meshes as convex hulls)
against Pinocchio's (coal, the same meshes' convex hulls) on real robots,
scenes built in Python, and what is refused."""

import pathlib

import numpy as np
import pytest

import dpik
from conftest import PinocchioModel, random_q, robots_dir, urdf

SRDF = {
    "panda": "panda_description/srdf/panda.srdf",
    "talos": "talos_data/srdf/talos.srdf",
    # COLLADA meshes, no SRDF: every pair.
    "kinova": None,
}


def pinocchio_geometry(name: str, model: PinocchioModel):
    """Pinocchio's collision model of the URDF, meshes as their convex
    hulls (coal), grouped by the link that carries them."""
    import coal

    pin = model.pin
    share = robots_dir().parents[1]  # …/share, which holds example-robot-data/
    gm = pin.buildGeomFromUrdf(model.model, urdf(name), pin.GeometryType.COLLISION, package_dirs=[str(share)])
    by_link = {}
    for g in gm.geometryObjects:
        if isinstance(g.geometry, coal.BVHModelBase):
            g.geometry.buildConvexRepresentation(False)
            g.geometry = g.geometry.convex
        by_link.setdefault(model.model.frames[g.parentFrame].name, []).append(g)
    return gm, by_link


def support(geometry, placement, n: np.ndarray) -> float:
    """max nᵀx over a coal solid at `placement` (world)."""
    import coal

    r, c = placement.rotation, placement.translation
    m = r.T @ n  # n in the solid's frame
    if isinstance(geometry, coal.Box):
        return float(n @ c + np.abs(m) @ geometry.halfSide)
    if isinstance(geometry, coal.Cylinder):
        along = abs(m[2])
        return float(n @ c + geometry.halfLength * along + geometry.radius * np.hypot(m[0], m[1]))
    if isinstance(geometry, coal.Sphere):
        return float(n @ c + geometry.radius * np.linalg.norm(n))
    points = np.array([geometry.points(i) for i in range(geometry.num_points)])
    return float(n @ c + (points @ m).max())


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize("name", ["panda", "talos", "kinova"])
def test_distances_are_certified_and_match_coal_where_coal_is_right(name, robots, pinocchio_models):
    """Each separated pair's distance d, its witness points and its normal n
    are checked by the separating-plane certificate on the hull vertices
    Pinocchio (coal) built from the same meshes: the slab between two of the
    links' solids along n is at least d − 1e-6 wide (a lower bound of their
    distance) and the witness points are d apart (an upper bound). coal's own distance is
    compared too; where it is larger than dpik's certified one, it is wrong
    (coal's hull walk stops short on some of Talos's and Kinova's meshes),
    counted and reported. Kinova's meshes are COLLADA: the same hulls as
    coal's (through assimp) means their nodes' transforms and units are read
    alike."""
    import coal

    robot, model = robots[name], pinocchio_models[name]
    srdf = SRDF[name] and str(robots_dir() / SRDF[name])
    geometry = dpik.Geometry(robot, srdf=srdf)
    gm, by_link = pinocchio_geometry(name, model)
    assert dict(geometry.solids) == {link: len(gs) for link, gs in by_link.items()}
    gd = gm.createData()
    pin = model.pin
    rng = np.random.default_rng(17)
    checked, agree, coal_wrong, touching, gap_worst, coal_worst = 0, 0, 0, 0, 0.0, 0.0
    for _ in range(10):
        q = random_q(robot, rng)
        pin.updateGeometryPlacements(model.model, model.data, gm, gd, model.q(q))
        near = {(p["a"], p["b"]): p for p in geometry.proximities(q, within=1e3)}
        assert len(near) == len(geometry.pairs)
        for a, b in geometry.pairs:
            p = near[(a, b)]
            d, n = p["distance"], p["normal"]
            if d > 1e-3:
                n = (p["point_b"] - p["point_a"]) / d
            assert np.linalg.norm(p["point_b"] - p["point_a"]) == pytest.approx(abs(d), abs=1e-9)
            placed = lambda link: [(g.geometry, gd.oMg[gm.getGeometryId(g.name)]) for g in by_link[link]]
            best = np.inf
            for ga, ma in placed(a):
                for gb, mb in placed(b):
                    best = min(best, coal.distance(ga, ma, gb, mb, coal.DistanceRequest(), coal.DistanceResult()))
            if d <= 1e-3:
                touching += 1
                continue
            # The nearest solids: one of a below the plane nᵀx = top, one of
            # b above nᵀx = bottom, so they are at least bottom − top apart.
            slab = max(
                -support(gb, mb, -n) - support(ga, ma, n) for ga, ma in placed(a) for gb, mb in placed(b)
            )
            gap_worst = max(gap_worst, d - slab)
            checked += 1
            if abs(best - d) < 1e-4:
                agree += 1
                coal_worst = max(coal_worst, abs(best - d))
            else:
                assert best > d, f"{a}–{b}: coal {best} nearer than dpik's certified {d}"
                coal_wrong += 1
    print(
        f"{name}: {checked} separated pairs certified to {gap_worst:.1e} m; coal agrees on {agree} "
        f"(to {coal_worst:.1e} m), is farther than the certificate on {coal_wrong}; {touching} in contact"
    )
    assert checked > 50
    # parry's GJK stops within 1e-6 m on Talos's larger hulls (4.6e-7 measured).
    assert gap_worst < 1e-6
    # coal is right on most pairs; where it is not, it is farther than a
    # certified distance (asserted above), never nearer.
    assert agree >= 0.7 * checked


def test_a_scene_built_in_python_measures_and_refuses_by_name(robots, tmp_path):
    robot = robots["panda"]
    scene = dpik.Scene()
    table = np.eye(4)
    table[:3, 3] = [0.5, 0.0, 0.2]
    scene.add_box("table", [0.4, 0.4, 0.02], table)
    scene.add_plane("floor", [0.0, 0.0, 1.0])
    scene.add_sphere("ball", 0.05, table)
    scene.add_capsule("post", 0.03, 0.5)
    scene.add_cylinder("can", 0.04, 0.1, table)
    assert scene.names == ["table", "floor", "ball", "post", "can"]
    with pytest.raises(dpik.InvalidInputError, match="obstacle 'table'.*already"):
        scene.add_box("table", [1, 1, 1])
    with pytest.raises(dpik.InvalidInputError, match="obstacle 'bad'.*radius -1"):
        scene.add_sphere("bad", -1.0)
    with pytest.raises(dpik.InvalidInputError, match="size"):
        scene.add_box("flat", [1, 1])
    with pytest.raises(dpik.InvalidInputError, match="obstacle 'part'.*cannot read mesh"):
        scene.add_mesh("part", tmp_path / "missing.stl")
    geometry = dpik.Geometry(robot, scene=scene)
    q = robot.neutral()
    near = geometry.proximities(q, within=10.0)
    hand_floor = [p for p in near if p["a"] == "panda_hand" and p["b"] == "floor"][0]
    assert hand_floor["obstacle"]
    # The floor is z = 0: the distance is the hand's lowest point's height.
    assert hand_floor["distance"] == pytest.approx(hand_floor["point_a"][2], abs=1e-9)
    assert np.allclose(hand_floor["normal"], [0.0, 0.0, -1.0])
    # The same scene from a TOML file.
    path = tmp_path / "scene.toml"
    path.write_text('[[obstacle]]\nname = "floor"\nplane = [0.0, 0.0, 1.0]\n')
    from_file = dpik.Geometry(robot, scene=dpik.Scene.from_toml(path))
    again = [p for p in from_file.proximities(q, within=10.0) if p["b"] == "floor"]
    assert [p["distance"] for p in again if p["a"] == "panda_hand"] == [hand_floor["distance"]]
    path.write_text('[[obstacle]]\nname = "floor"\nplane = [0.0, 0.0]\n')
    with pytest.raises(dpik.InvalidInputError, match="scene.toml"):
        dpik.Scene.from_toml(path)
    with pytest.raises(dpik.InvalidInputError, match="'nose'"):
        dpik.Geometry(robot, pairs=[("panda_hand", "nose")])
    with pytest.raises(dpik.InvalidInputError, match=r"expected shape \(9,\)"):
        geometry.proximities(np.zeros(3))
    only = dpik.Geometry(robot, pairs=[("panda_link0", "panda_hand")])
    assert only.pairs == [("panda_link0", "panda_hand")]


def test_a_missing_mesh_is_a_urdf_error_naming_link_and_file(tmp_path):
    path = tmp_path / "r.urdf"
    path.write_text(
        '<robot name="r"><link name="base"/><link name="arm"><collision><geometry>'
        '<mesh filename="meshes/arm.dae"/></geometry></collision></link>'
        '<joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>'
    )
    robot = dpik.Robot.from_urdf(path)
    with pytest.raises(dpik.UrdfError, match=r"link 'arm'.*meshes/arm.dae"):
        dpik.Geometry(robot)
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "arm.dae").write_text("<COLLADA><broken")
    with pytest.raises(dpik.UrdfError, match=r"link 'arm'.*cannot read mesh .*arm.dae"):
        dpik.Geometry(robot)
    path.write_text(path.read_text().replace("arm.dae", "arm.ply"))
    (tmp_path / "meshes" / "arm.ply").write_text("ply")
    with pytest.raises(dpik.UrdfError, match=r"'\.ply' file; dpik reads STL, OBJ and COLLADA"):
        dpik.Geometry(dpik.Robot.from_urdf(path))
