"""Mesh visuals embedded in the log: one model per mesh visual, the meshes' own vertices, where they are drawn.

References are independent of the code under test: mesh visuals counted in the URDF's XML (xml.etree), face
counts read from the binary STL header, COLLADA vertices read from the file's ``float_array``, the mesh files
loaded afresh with trimesh, quaternions from the URDF's ``rpy`` in closed form, and the published
``foxglove.SceneUpdate`` schema vendored under ``tests/schemas/``. Where a model is drawn follows the viewers'
rule for glTF (they turn a glTF scene by Rx(+90°), y-up to z-up; Lichtblick's ``ModelCache``).
"""

from __future__ import annotations

import base64
import io
import json
import math
import shutil
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from comanip.data import example_robot_data_urdf, penducobot_urdf
from comanip.exceptions import InvalidParameter, MalformedURDF, URDFFileNotFound
from comanip.log.meshes import GLB_MEDIA_TYPE, mesh_scene, resolve_mesh_filename
from comanip.log.schemas import SCHEMAS, Topic, viewer_rule_violations

DATA = Path(__file__).parent / "data"
SCHEMA_DIR = Path(__file__).parent / "schemas"
PRIMITIVE_ARRAYS = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
ROT_X_PLUS_90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # y -> z, z -> -y
TOL_M = 1e-6  # [m] glTF stores float32 positions: ~1e-8 m of round-off on meshes of ~0.1-1 m


def _pendulum() -> Path:
    return example_robot_data_urdf("double_pendulum_description", "double_pendulum_continuous.urdf")


def _mesh_visuals(urdf: Path | str) -> list[tuple[str, str]]:
    """(link, filename) of every <link><visual><geometry><mesh>, from the XML alone."""
    root = ET.fromstring(Path(urdf).read_text() if isinstance(urdf, Path) else urdf)
    return [(link.get("name"), mesh.get("filename"))
            for link in root.findall("link") for mesh in link.findall("visual/geometry/mesh")]


def _decoded(model: dict) -> trimesh.Scene:
    data = base64.b64decode(model["data"], validate=True)
    assert data[:4] == b"glTF"  # the glTF-binary magic
    return trimesh.load(io.BytesIO(data), file_type="glb", force="scene")


def _drawn_points(scene: trimesh.Scene) -> np.ndarray:
    """Vertices of a decoded model as a viewer places them in the model's frame: the glTF node transforms,
    then the viewers' Rx(+90°)."""
    pts = [trimesh.transform_points(scene.geometry[name].vertices, matrix)
           for matrix, name in (scene.graph[node] for node in scene.graph.nodes_geometry)]
    return np.vstack(pts) @ ROT_X_PLUS_90.T


def _farthest_nearest(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance from a point of one set to the nearest point of the other."""
    return max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max()) if len(a) and len(b) else math.inf


def _stl_face_count(path: Path) -> int:
    with open(path, "rb") as f:
        head = f.read(84)
    return struct.unpack("<I", head[80:84])[0]


def _quat_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF rpy (fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll)) as (x, y, z, w)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def _box_stl(path: Path, extents=(0.1, 0.2, 0.3)) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=extents)
    path.parent.mkdir(parents=True, exist_ok=True)
    box.export(path)
    return box


def _urdf(links: str, materials: str = "") -> str:
    return f'<?xml version="1.0"?>\n<robot name="r">{materials}{links}</robot>'


# --------------------------------------------------------------------------- #
# the acceptance: one embedded model per mesh visual                           #
# --------------------------------------------------------------------------- #
def test_double_pendulum_has_one_embedded_model_per_mesh_visual():
    urdf = _pendulum()
    visuals = _mesh_visuals(urdf)
    assert len(visuals) == 3
    scene = mesh_scene(urdf)
    assert scene is not None and scene.warnings == ()
    ents = scene.update["entities"]
    assert scene.count == len(ents) == len(visuals)
    assert sum(len(e["models"]) for e in ents) == len(visuals)
    assert [e["frame_id"] for e in ents] == [link for link, _ in visuals]
    assert len({e["id"] for e in ents}) == len(ents)
    assert scene.update["deletions"] == []
    for e, (_, filename) in zip(ents, visuals):
        assert e["frame_locked"] is True and e["lifetime"] == {"sec": 0, "nsec": 0}
        assert e["metadata"] == [{"key": "mesh", "value": filename}]
        for name in PRIMITIVE_ARRAYS[:-1]:
            assert e[name] == []
        (model,) = e["models"]
        assert model["url"] == "" and model["media_type"] == GLB_MEDIA_TYPE
    json.dumps(scene.update, allow_nan=False)  # what the log writes: finite numbers only
    assert Topic.MESHES == "/comanip/meshes"


def test_embedded_stl_meshes_are_the_files_own_drawn_in_place():
    scene = mesh_scene(_pendulum())
    share = example_robot_data_urdf("double_pendulum_description", "double_pendulum_continuous.urdf").parents[1]
    for model_info, entity in zip(scene.models, scene.update["entities"]):
        source = share / "meshes" / Path(model_info.filename).name
        assert model_info.path.resolve() == source.resolve()
        reference = trimesh.load(source)  # loaded afresh: the same merge of STL corners into vertices
        decoded = _decoded(entity["models"][0])
        n_vertices = sum(len(g.vertices) for g in decoded.geometry.values())
        n_faces = sum(len(g.faces) for g in decoded.geometry.values())
        assert n_vertices == len(reference.vertices) == model_info.vertices
        assert n_faces == _stl_face_count(source)
        assert _farthest_nearest(_drawn_points(decoded), np.asarray(reference.vertices)) < TOL_M


def test_stl_models_take_the_urdf_colour_and_identity_origin():
    root = ET.fromstring(_pendulum().read_text())
    colours = [[float(v) for v in link.find("visual/material/color").get("rgba").split()]
               for link in root.findall("link")]
    for entity, rgba in zip(mesh_scene(_pendulum()).update["entities"], colours):
        model = entity["models"][0]
        assert model["override_color"] is True  # an STL has no material: the URDF layer paints it
        assert [model["color"][c] for c in "rgba"] == pytest.approx(rgba, abs=0)
        assert model["pose"] == {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                 "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
        assert model["scale"] == {"x": 1.0, "y": 1.0, "z": 1.0}


def test_ur5_collada_visuals_all_embedded_with_their_vertices():
    urdf = example_robot_data_urdf("ur_description", "ur5_robot.urdf")
    visuals = _mesh_visuals(urdf)
    scene = mesh_scene(urdf)
    assert scene.warnings == ()
    assert scene.count == len(visuals) == 7
    assert [m.link for m in scene.models] == [link for link, _ in visuals]
    for model_info, entity in zip(scene.models, scene.update["entities"]):
        assert model_info.path.suffix == ".dae" and model_info.filename.endswith(model_info.path.name)
        reference = trimesh.load_scene(model_info.path)
        decoded = _decoded(entity["models"][0])
        assert (sum(len(g.vertices) for g in decoded.geometry.values())
                == sum(len(g.vertices) for g in reference.geometry.values()))
        assert entity["models"][0]["override_color"] is False  # COLLADA keeps its own materials
    assert scene.size < 4e6  # bytes embedded: 2.8 MB measured


# --------------------------------------------------------------------------- #
# origin, scale, colour, COLLADA frames                                        #
# --------------------------------------------------------------------------- #
def test_origin_scale_and_named_material(tmp_path):
    _box_stl(tmp_path / "meshes" / "box.stl")
    rpy = (0.3, -1.1, 2.5)
    urdf = _urdf(
        '<link name="base"><visual><origin xyz="0.1 -0.2 0.3" rpy="0.3 -1.1 2.5"/>'
        '<geometry><mesh filename="meshes/box.stl" scale="0.5 2 1"/></geometry>'
        '<material name="steel"/></visual></link>',
        '<material name="steel"><color rgba="0.2 0.3 0.4 0.5"/></material>')
    (tmp_path / "r.urdf").write_text(urdf)
    scene = mesh_scene(tmp_path / "r.urdf")
    (model,) = scene.update["entities"][0]["models"]
    assert model["pose"]["position"] == pytest.approx({"x": 0.1, "y": -0.2, "z": 0.3}, abs=1e-15)
    q = np.array([model["pose"]["orientation"][c] for c in "xyzw"])
    ref = _quat_from_rpy(*rpy)
    assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-12
    assert model["scale"] == {"x": 0.5, "y": 2.0, "z": 1.0}
    assert model["color"] == pytest.approx({"r": 0.2, "g": 0.3, "b": 0.4, "a": 0.5}, abs=0)
    assert model["override_color"] is True


def test_uniform_scale_and_urdf_text_with_base_dir(tmp_path):
    _box_stl(tmp_path / "box.stl")
    urdf = _urdf('<link name="a"><visual><geometry><mesh filename="box.stl" scale="0.001"/></geometry>'
                 '</visual></link>')
    scene = mesh_scene(urdf, base_dir=tmp_path)
    assert scene.count == 1 and scene.update["entities"][0]["models"][0]["scale"] == {"x": 0.001, "y": 0.001,
                                                                                      "z": 0.001}


def test_collada_y_up_in_centimetres_is_drawn_z_up_in_metres(tmp_path):
    dae = DATA / "tetrahedron_y_up_cm.dae"
    ns = {"c": "http://www.collada.org/2005/11/COLLADASchema"}
    raw = np.array(ET.parse(dae).getroot().find(".//c:float_array", ns).text.split(), dtype=float).reshape(-1, 3)
    # the viewers' URDF layer: COLLADA's <unit meter> scale, then Rx(+90°) for Y_UP
    expected = (0.01 * raw) @ ROT_X_PLUS_90.T
    shutil.copy(dae, tmp_path / "tetra.dae")
    urdf = _urdf('<link name="a"><visual><geometry><mesh filename="tetra.dae"/></geometry></visual></link>')
    scene = mesh_scene(urdf, base_dir=tmp_path)
    assert scene.warnings == () and scene.count == 1
    model = scene.update["entities"][0]["models"][0]
    decoded = _decoded(model)
    assert sum(len(g.vertices) for g in decoded.geometry.values()) == len(raw) == scene.models[0].vertices
    assert _farthest_nearest(_drawn_points(decoded), expected) < 1e-7
    assert model["override_color"] is False


def test_primitive_visuals_are_left_to_the_urdf_layer(tmp_path):
    _box_stl(tmp_path / "m.stl")
    urdf = _urdf('<link name="a"><visual><geometry><box size="1 1 1"/></geometry></visual>'
                 '<visual><geometry><mesh filename="m.stl"/></geometry></visual>'
                 '<visual><geometry><sphere radius="1"/></geometry></visual></link>'
                 '<link name="b"><visual><geometry><cylinder radius="1" length="2"/></geometry></visual></link>')
    scene = mesh_scene(urdf, base_dir=tmp_path)
    assert scene.count == 1 and scene.update["entities"][0]["frame_id"] == "a"


def test_no_mesh_visual_gives_none():
    assert mesh_scene(penducobot_urdf()) is None
    assert mesh_scene(example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf")) is None


# --------------------------------------------------------------------------- #
# meshes that cannot be had are warnings, not failures                         #
# --------------------------------------------------------------------------- #
def test_missing_and_unreadable_meshes_are_warnings_naming_the_file(tmp_path):
    _box_stl(tmp_path / "meshes" / "good.stl")
    (tmp_path / "meshes" / "broken.stl").write_bytes(b"this is not a mesh")
    urdf = _urdf(
        '<link name="a"><visual><geometry><mesh filename="meshes/gone.stl"/></geometry></visual></link>'
        '<link name="b"><visual><geometry><mesh filename="meshes/good.stl"/></geometry></visual></link>'
        '<link name="c"><visual><geometry><mesh filename="package://nowhere_pkg/meshes/x.dae"/></geometry>'
        '</visual></link>'
        '<link name="d"><visual><geometry><mesh filename="meshes/broken.stl"/></geometry></visual></link>')
    (tmp_path / "r.urdf").write_text(urdf)
    scene = mesh_scene(tmp_path / "r.urdf")
    assert [m.link for m in scene.models] == ["b"]
    assert len(scene.warnings) == 3
    for text, name in zip(scene.warnings, ("meshes/gone.stl", "package://nowhere_pkg/meshes/x.dae",
                                           "meshes/broken.stl")):
        assert name in text
    assert "ROS_PACKAGE_PATH" in scene.warnings[1]


def test_every_mesh_missing_still_returns_the_warnings(tmp_path):
    urdf = _urdf('<link name="a"><visual><geometry><mesh filename="nope.stl"/></geometry></visual></link>')
    scene = mesh_scene(urdf, base_dir=tmp_path)
    assert scene is not None and scene.count == 0 and scene.update["entities"] == []
    assert "nope.stl" in scene.warnings[0]


def test_max_bytes_leaves_later_meshes_out_with_a_warning():
    full = mesh_scene(_pendulum())
    first = full.models[0].size
    scene = mesh_scene(_pendulum(), max_bytes=first + 1)
    assert [m.link for m in scene.models] == ["base_link"] and scene.size <= first + 1
    assert len(scene.warnings) == 2
    assert "link1.stl" in scene.warnings[0] and "link2.stl" in scene.warnings[1]


# --------------------------------------------------------------------------- #
# finding mesh files                                                           #
# --------------------------------------------------------------------------- #
def test_package_urls_resolve_by_folder_name_package_xml_and_ros_package_path(tmp_path, monkeypatch):
    pkg = tmp_path / "ws" / "src" / "folder_of_arm"
    _box_stl(pkg / "meshes" / "m.stl")
    (pkg / "package.xml").write_text('<?xml version="1.0"?><package format="3"><name>arm_pkg</name></package>')
    urdf_dir = pkg / "urdf"
    urdf_dir.mkdir()
    # the URDF inside its package: found through the package.xml of a parent folder
    got = resolve_mesh_filename("package://arm_pkg/meshes/m.stl", base_dir=urdf_dir)
    assert got == pkg / "meshes" / "m.stl"
    # a URDF elsewhere: the package found in package_dirs, or in $ROS_PACKAGE_PATH
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    assert resolve_mesh_filename("package://arm_pkg/meshes/m.stl", base_dir=elsewhere) is None
    assert resolve_mesh_filename("package://arm_pkg/meshes/m.stl", base_dir=elsewhere,
                                 package_dirs=[pkg]) == pkg / "meshes" / "m.stl"
    assert resolve_mesh_filename("package://folder_of_arm/meshes/m.stl", base_dir=elsewhere,
                                 package_dirs=[pkg.parent]) == pkg / "meshes" / "m.stl"
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(pkg.parent))
    assert resolve_mesh_filename("package://arm_pkg/meshes/m.stl", base_dir=elsewhere) == pkg / "meshes" / "m.stl"
    # file:// and absolute paths
    assert resolve_mesh_filename((pkg / "meshes" / "m.stl").as_uri(), base_dir=elsewhere) == pkg / "meshes" / "m.stl"
    assert resolve_mesh_filename(str(pkg / "meshes" / "m.stl"), base_dir=elsewhere) == pkg / "meshes" / "m.stl"


def test_example_robot_data_package_resolves_from_any_folder(tmp_path):
    filename = "package://example-robot-data/robots/double_pendulum_description/meshes/link1.stl"
    got = resolve_mesh_filename(filename, base_dir=tmp_path)
    assert got is not None and got.resolve() == (_pendulum().parents[1] / "meshes" / "link1.stl").resolve()


# --------------------------------------------------------------------------- #
# schema, timestamp, errors                                                    #
# --------------------------------------------------------------------------- #
def test_scene_update_validates_against_the_published_and_the_logs_schema():
    scene = mesh_scene(_pendulum(), stamp_ns=1_700_000_000_123_456_789)
    message = json.loads(json.dumps(scene.update, allow_nan=False))
    for e in message["entities"]:
        assert e["timestamp"] == {"sec": 1_700_000_000, "nsec": 123_456_789}
    published = SCHEMA_DIR / "SceneUpdate.json"
    if not published.is_file():
        pytest.skip("the published foxglove.SceneUpdate schema is not vendored under tests/schemas/")
    jsonschema.validate(message, json.loads(published.read_text()))
    # the schema the log registers for the topic: valid for the message, acceptable to the viewers, and with
    # models[].data base64-encoded (the viewers decode the string into bytes only where the schema says so)
    ours = SCHEMAS["foxglove.SceneUpdate"]
    jsonschema.validate(message, ours)
    assert viewer_rule_violations(ours) == []
    data = ours["properties"]["entities"]["items"]["properties"]["models"]["items"]["properties"]["data"]
    assert data.get("contentEncoding") == "base64"


def test_urdf_errors():
    with pytest.raises(URDFFileNotFound):
        mesh_scene("no/such/robot.urdf")
    with pytest.raises(MalformedURDF, match="XML syntax error"):
        mesh_scene("<robot name='r'><link name='a'></robot>")
    with pytest.raises(InvalidParameter, match="stamp_ns"):
        mesh_scene(_pendulum(), stamp_ns=-1)
    with pytest.raises(InvalidParameter, match="max_bytes"):
        mesh_scene(_pendulum(), max_bytes=1.5e6)


# --------------------------------------------------------------------------- #
# end to end: the log of a mesh robot                                          #
# --------------------------------------------------------------------------- #
def test_a_mesh_robots_log_has_one_embedded_model_per_mesh_visual(tmp_path):
    """`comanip simulate --urdf` on example-robot-data's double pendulum (three STL visuals behind package://):
    /comanip/meshes holds one model per mesh visual of the URDF, each on a link frame that /tf publishes."""
    from mcap.reader import make_reader

    from comanip.cli import main

    urdf = _pendulum()
    out = tmp_path / "dp.mcap"
    code = main(["simulate", "--urdf", str(urdf), "--passive", "joint2", "--handle", "link1",
                 "--handle-offset", "0,0,0.1", "--duration", "0.3", "--out", str(out), "-q"])
    assert code == 0
    meshes, tf_children = [], set()
    with open(out, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[Topic.MESHES, "/tf"]):
            payload = json.loads(message.data)
            if channel.topic == Topic.MESHES:
                meshes.append(payload)
            else:
                tf_children.update(t["child_frame_id"] for t in payload["transforms"])
    assert len(meshes) == 1, "the meshes are written once"
    entities = meshes[0]["entities"]
    visuals = _mesh_visuals(urdf)
    assert len(visuals) == 3
    assert sum(len(e["models"]) for e in entities) == len(visuals)
    assert sorted(e["frame_id"] for e in entities) == sorted(link for link, _ in visuals)
    assert {e["frame_id"] for e in entities} <= tf_children
    for e in entities:
        for model in e["models"]:
            assert model["media_type"] == GLB_MEDIA_TYPE and len(_decoded(model).geometry) >= 1
    jsonschema.validate(meshes[0], json.loads((SCHEMA_DIR / "SceneUpdate.json").read_text()))


def test_a_robot_without_mesh_visuals_has_no_meshes_channel(tmp_path):
    from mcap.reader import make_reader

    from comanip.cli import main

    out = tmp_path / "p.mcap"
    assert main(["simulate", "--duration", "0.2", "--out", str(out), "-q"]) == 0
    with open(out, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert Topic.MESHES not in topics and "/comanip/state" in topics
