"""[[obstacles]] tables -> Obstacle: shapes, transforms, and errors that name key and choices."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from retarget.errors import ConfigError
from retarget.obstacles import Box, Capsule, Mesh, Plane, Sphere, obstacle_from_config, obstacles_from_config


def test_analytic_entries(tmp_path):
    obs = obstacles_from_config([
        {"sphere": {"center": [0.2, 1.0, 0.4], "radius": 0.15}, "threshold": 0.2, "name": "ball"},
        {"box": {"center": [0, 0.5, 0], "size": [1, 1, 1], "rotate": [0, 45, 0]}, "repulsion": "seed"},
        {"capsule": {"a": [0, 0, 0], "b": [0, 1, 0], "radius": 0.1}},
        {"plane": {"point": [0, 0, 0], "normal": [0, 1, 0]}},
    ], tmp_path)
    s, b, c, p = obs
    assert isinstance(s, Sphere) and s.name == "ball" and s.threshold == 0.2 and s.repulsion == "bone"
    assert isinstance(b, Box) and b.repulsion == "seed" and b.threshold == 0.10 and b.name == "box1"
    # rotated 45 degrees about y: the corner direction along x is sqrt(2)/2 away
    assert b.clearance([[0.75, 0.5, 0.0]])[0][0] == pytest.approx(0.75 - np.sqrt(0.5), abs=1e-12)
    assert isinstance(c, Capsule) and isinstance(p, Plane)


def test_mesh_entry_relative_path_and_transform(tmp_path):
    (tmp_path / "obst").mkdir()
    trimesh.creation.icosphere(subdivisions=2, radius=1.0).export(tmp_path / "obst" / "ball.stl")
    ob = obstacle_from_config({"mesh": "obst/ball.stl", "translate": [0, 1, 0], "scale": 0.1,
                               "rotate": [30, 0, 0]}, tmp_path, 0)
    assert isinstance(ob, Mesh) and ob.name == "ball" and ob.watertight
    np.testing.assert_allclose(ob.bounds(), [[-0.1, 0.9, -0.1], [0.1, 1.1, 0.1]], atol=0.01)
    assert ob.clearance([[0, 1, 0]])[0][0] < -0.09
    again = obstacle_from_config({"mesh": "obst/ball.stl", "translate": [0, 1, 0], "scale": 0.1,
                                  "rotate": [30, 0, 0]}, tmp_path, 3)
    assert again is ob  # cached per file and placement


BAD = [
    ({}, "obstacles[0]", "needs exactly one of mesh, sphere, box, capsule, plane; got none"),
    ({"sphere": {"center": [0, 0, 0], "radius": 1}, "plane": {}}, "obstacles[0]", "got sphere, plane"),
    ({"sphere": {"center": [0, 0, 0], "radius": 1}, "colour": "red"}, "obstacles[0].colour",
     "unknown key 'colour'; valid keys: sphere, threshold, repulsion, name"),
    ({"sphere": {"center": [0, 0, 0], "radius": 1}, "translate": [0, 0, 0]}, "obstacles[0].translate",
     "valid keys: sphere, threshold, repulsion, name"),
    ({"sphere": {"centre": [0, 0, 0], "radius": 1}}, "obstacles[0].sphere.centre", "valid keys: center, radius"),
    ({"sphere": {"radius": 1}}, "obstacles[0].sphere.center", "missing; sphere needs center, radius"),
    ({"sphere": {"center": [0, 0], "radius": 1}}, "obstacles[0].sphere.center", "must be a list of 3 numbers"),
    ({"sphere": {"center": [0, 0, "x"], "radius": 1}}, "obstacles[0].sphere.center[2]", "finite number"),
    ({"sphere": {"center": [0, 0, 0], "radius": -1}}, "obstacles[0].sphere.radius", "must be > 0"),
    ({"sphere": {"center": [0, 0, 0], "radius": 1}, "repulsion": "push"}, "obstacles[0].repulsion",
     "unknown value 'push'; choices: bone, seed"),
    ({"sphere": {"center": [0, 0, 0], "radius": 1}, "threshold": -0.1}, "obstacles[0].threshold", ">= 0"),
    ({"sphere": {"center": [0, 0, 0], "radius": 1}, "threshold": True}, "obstacles[0].threshold", "finite number"),
    ({"box": {"center": [0, 0, 0], "size": [1, 0, 1]}}, "obstacles[0].box.size", "must be > 0 on every axis"),
    ({"plane": {"point": [0, 0, 0], "normal": [0, 0, 0]}}, "obstacles[0].plane.normal", "non-zero"),
    ({"sphere": [0, 0, 0]}, "obstacles[0].sphere", "must be an inline table"),
    ({"mesh": "nowhere.obj"}, "obstacles[0].mesh", "no such file"),
    ({"mesh": 3}, "obstacles[0].mesh", "must be a file path"),
]


@pytest.mark.parametrize("table,key,text", BAD)
def test_errors_name_key_and_choices(table, key, text, tmp_path):
    with pytest.raises(ConfigError) as err:
        obstacle_from_config(table, tmp_path, 0)
    assert err.value.key == key
    assert text in str(err.value)


def test_mesh_errors(tmp_path):
    trimesh.creation.box().export(tmp_path / "b.obj")
    (tmp_path / "junk.stl").write_text("solid nothing\nendsolid\n")
    with pytest.raises(ConfigError, match=r"obstacles\[1\]\.scale: must be > 0"):
        obstacle_from_config({"mesh": "b.obj", "scale": [1, 0, 1]}, tmp_path, 1)
    with pytest.raises(ConfigError, match=r"obstacles\[0\]\.engine: unknown value 'gpu'; choices: auto, igl"):
        obstacle_from_config({"mesh": "b.obj", "engine": "gpu"}, tmp_path, 0)
    with pytest.raises(ConfigError, match=r"obstacles\[0\]\.mesh: cannot load junk\.stl"):
        obstacle_from_config({"mesh": "junk.stl"}, tmp_path, 0)
    with pytest.raises(ConfigError, match="array of tables"):
        obstacles_from_config({"mesh": "b.obj"}, tmp_path)
