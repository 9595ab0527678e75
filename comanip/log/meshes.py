"""A URDF's mesh visuals, embedded in the log, so that a viewer with no access to the mesh files still draws them.

A web viewer (Foxglove, Lichtblick) resolves neither ``package://`` nor relative mesh paths of the URDF on
``/robot_description``: such links are drawn as nothing. :func:`mesh_scene` reads the URDF's visuals with
yourdfpy, loads every ``<mesh>`` with trimesh, and returns one ``foxglove.SceneUpdate`` holding, per mesh
visual, a ``SceneEntity`` frame-locked to the visual's link (the log's ``/tf`` publishes every link frame) whose
one ``ModelPrimitive`` embeds the mesh as glTF-binary. The log writes it once, at the start, on
``/comanip/meshes``, with the log's ``foxglove.SceneUpdate`` schema (:data:`comanip.log.schemas.SCHEMAS`):
its ``models[].data`` must carry ``contentEncoding: base64``, without which the viewers leave the base64 text
undecoded and draw nothing. Boxes, cylinders and spheres are left to the URDF layer, which draws them.

Geometry. A point ``p`` of the mesh file is drawn at ``F · O · S · C · p`` in the world, with ``F`` the link's
frame, ``O`` the visual's ``<origin>`` (the model's ``pose``), ``S = diag(scale)`` the ``<mesh scale>`` (the
model's ``scale``) and ``C`` the file's own frame as the viewers' URDF layer reads it: the identity for STL and
OBJ; for COLLADA, the ``<unit meter>`` factor and, if ``<up_axis>`` is ``Y_UP``, a quarter turn about x
(``Rx(+90°)``: y up becomes z up). The viewers turn every glTF model by ``Rx(+90°)`` (glTF is y-up, the scene
z-up), so the embedded glTF puts ``Rx(−90°) · C`` as its root node's transform over the file's own
vertices: drawn, ``F · O · S · Rx(+90°) · Rx(−90°) · C · p = F · O · S · C · p``. The vertices themselves
are the file's, as trimesh loads them (no merging, no simplification).

Colour, as the URDF layer does it: a COLLADA or glTF mesh keeps its own materials (``override_color`` false);
an STL or OBJ mesh is painted with the visual's URDF colour (its ``<material><color>``, or the robot-level
material it names), or a neutral grey without one.

Mesh files are found (:func:`resolve_mesh_filename`) from ``package://NAME/…``, ``file://…``, absolute and
relative paths, against the URDF's folder, ``package_dirs``, ``$ROS_PACKAGE_PATH`` and the installed
example-robot-data. A mesh that cannot be found or read is a warning naming the file (the other meshes still
come), never an error. The embedded bytes are bounded by ``max_bytes`` (meshes past it are skipped, with a
warning); a 6-joint arm's COLLADA visuals are a few MB, and base64 adds a third.
"""

from __future__ import annotations

import base64
import functools
import importlib.metadata
import io
import math
import os
import urllib.parse
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from comanip.exceptions import ComanipError, InvalidParameter, MalformedURDF, URDFFileNotFound
from comanip.model import PlanarArm
from comanip.model.urdf import urdf_tree

__all__ = [
    "DEFAULT_MAX_BYTES",
    "GLB_MEDIA_TYPE",
    "MeshModel",
    "MeshScene",
    "arm_mesh_scene",
    "mesh_scene",
    "resolve_mesh_filename",
]

GLB_MEDIA_TYPE = "model/gltf-binary"
DEFAULT_MAX_BYTES = 64 * 2**20  # embedded mesh bytes per log (before base64)

_DEFAULT_COLOR = (0.7, 0.7, 0.7, 1.0)  # an STL visual without a URDF colour
_OWN_MATERIALS = (".dae", ".gltf", ".glb")  # files whose materials the URDF layer keeps
_ROT_X_MINUS_90 = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
_ROT_X_PLUS_90 = _ROT_X_MINUS_90.T.copy()
_PRIMITIVE_ARRAYS = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts")


# --------------------------------------------------------------------------- #
# results                                                                      #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class MeshModel:
    """One embedded mesh visual: the entity ``entity_id`` on ``link``'s frame, from ``filename`` (as the URDF
    writes it) found at ``path``; ``vertices`` and ``faces`` of the embedded mesh, ``size`` its bytes."""

    link: str
    entity_id: str
    filename: str
    path: Path
    media_type: str
    vertices: int
    faces: int
    size: int


@dataclass(frozen=True)
class MeshScene:
    """The mesh visuals of a URDF as one ``foxglove.SceneUpdate``.

    ``update`` is the message, ready for JSON (finite numbers, ``data`` in base64): one entity per embedded
    model, every primitive array of the published schema present (empty but ``models``), no deletions.
    ``models`` lists what was embedded, ``warnings`` each mesh visual left out and why (file missing,
    unreadable, past ``max_bytes``), one sentence each naming the file.
    """

    update: dict[str, Any]
    models: tuple[MeshModel, ...]
    warnings: tuple[str, ...]

    @property
    def count(self) -> int:
        """Number of embedded models (one per mesh visual that loaded)."""
        return len(self.models)

    @property
    def size(self) -> int:
        """Embedded mesh bytes, before base64 (the JSON text is about 4/3 of it)."""
        return sum(m.size for m in self.models)


# --------------------------------------------------------------------------- #
# finding mesh files                                                           #
# --------------------------------------------------------------------------- #
@functools.lru_cache(maxsize=256)
def _package_xml_name(folder: str) -> str | None:
    try:
        root = ET.parse(os.path.join(folder, "package.xml")).getroot()
    except (OSError, ET.ParseError):
        return None
    name = root.findtext("name")
    return name.strip() if name else None


@functools.lru_cache(maxsize=1)
def _example_robot_data_share() -> Path | None:
    """example-robot-data's ``share/example-robot-data`` folder (its URDFs' ``package://example-robot-data``)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    anchor = next((f for f in dist.files or () if str(f).endswith("share/example-robot-data/package.xml")), None)
    return Path(str(dist.locate_file(anchor))).parent if anchor is not None else None


def _is_package(folder: Path, name: str) -> bool:
    return folder.is_dir() and (folder.name == name or _package_xml_name(str(folder)) == name)


def _package_roots(name: str, base_dir: Path, package_dirs: Sequence[Path]) -> Iterator[Path]:
    """Folders that may be the package ``name``: in ``package_dirs`` and ``$ROS_PACKAGE_PATH`` (each one, or a
    folder just inside it), the URDF's folder and its parents, and the installed example-robot-data."""
    ros = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    for d in (*package_dirs, *ros):
        if _is_package(d, name):
            yield d
        if (d / name).is_dir():
            yield d / name
        try:
            children = sorted(c for c in d.iterdir() if c.is_dir())
        except OSError:
            continue
        for c in children:
            if _package_xml_name(str(c)) == name:
                yield c
    for d in (base_dir, *base_dir.parents):
        if _is_package(d, name):
            yield d
    share = _example_robot_data_share()
    if share is not None and _is_package(share, name):
        yield share


def resolve_mesh_filename(filename: str, *, base_dir: str | os.PathLike[str],
                          package_dirs: Sequence[str | os.PathLike[str]] = ()) -> Path | None:
    """The file a URDF ``<mesh filename>`` names, or None when none is found.

    - ``package://NAME/SUB``: ``SUB`` in the first folder that is the package ``NAME`` (a folder called
      ``NAME``, or whose ``package.xml`` says ``<name>NAME</name>``) among the folders of ``package_dirs`` and
      ``$ROS_PACKAGE_PATH`` and the folders just inside them, ``base_dir`` and its parents, and the installed
      example-robot-data; else ``SUB`` under ``base_dir`` or one of its parents.
    - ``file:///PATH``: ``PATH``. An absolute path: itself. A relative path: under ``base_dir`` (the URDF's
      folder).
    """
    base = Path(base_dir).resolve()
    dirs = [Path(d) for d in package_dirs]
    if filename.startswith("package://"):
        name, _, sub = filename[len("package://"):].partition("/")
        if not sub:
            return None
        for root in _package_roots(name, base, dirs):
            if (root / sub).is_file():
                return root / sub
        for d in (base, *base.parents):
            if (d / sub).is_file():
                return d / sub
        return None
    if filename.startswith("file://"):
        path = Path(urllib.parse.unquote(urllib.parse.urlparse(filename).path))
    else:
        path = Path(filename)
        if not path.is_absolute():
            path = base / path
    return path if path.is_file() else None


def _searched(filename: str, base_dir: Path, package_dirs: Sequence[Path]) -> str:
    if filename.startswith("package://"):
        name = filename[len("package://"):].partition("/")[0]
        where = "the given package_dirs, " if package_dirs else ""
        return (f"package {name!r} looked for in {where}$ROS_PACKAGE_PATH, {str(base_dir)!r} and its parents, "
                f"and example-robot-data; add the folder holding package {name!r} to $ROS_PACKAGE_PATH")
    return f"relative paths are taken from the URDF's folder {str(base_dir)!r}"


# --------------------------------------------------------------------------- #
# loading and embedding                                                        #
# --------------------------------------------------------------------------- #
def _collada_frame(path: Path) -> np.ndarray:
    """``C`` of a COLLADA file as the viewers read it: ``<unit meter>`` and, for ``Y_UP``, ``Rx(+90°)``."""
    up, unit = "Y_UP", 1.0  # COLLADA's defaults
    try:
        with open(path, "rb") as f:
            for _, el in ET.iterparse(f, events=("end",)):
                tag = el.tag.rsplit("}", 1)[-1]
                if tag == "up_axis":
                    up = (el.text or "").strip().upper()
                elif tag == "unit":
                    unit = float(el.get("meter", "1"))
                elif tag == "asset":  # the document's <asset> comes first and holds both
                    break
    except (OSError, ET.ParseError, ValueError):
        pass
    frame = np.diag([unit, unit, unit, 1.0]) if math.isfinite(unit) and unit > 0 else np.eye(4)
    return _ROT_X_PLUS_90 @ frame if up == "Y_UP" else frame


def _glb(path: Path) -> tuple[bytes, int, int]:
    """The mesh file as glTF-binary (root transform ``Rx(−90°) · C``), its vertex and face counts."""
    import trimesh

    scene = trimesh.load_scene(str(path))
    meshes = list(scene.geometry.values())
    if not meshes:
        raise ValueError("it holds no geometry")
    frame = _collada_frame(path) if path.suffix.lower() == ".dae" else np.eye(4)
    scene.apply_transform(_ROT_X_MINUS_90 @ frame)
    data = scene.export(file_type="glb")
    vertices = sum(len(getattr(m, "vertices", ())) for m in meshes)
    faces = sum(len(getattr(m, "faces", ())) for m in meshes)
    return bytes(data), int(vertices), int(faces)


def _quaternion_xyzw(matrix: np.ndarray) -> list[float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix, w ≥ 0 (Shepperd's method)."""
    r = np.asarray(matrix, dtype=float)[:3, :3]
    t = np.trace(r)
    if t > 0.0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + r[i, i] - r[j, j] - r[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    q_arr = np.array(q) / np.linalg.norm(q)
    if q_arr[3] < 0.0:
        q_arr = -q_arr
    return [float(v) for v in q_arr]


def _scale(scale: Any) -> list[float]:
    if scale is None:
        return [1.0, 1.0, 1.0]
    s = np.atleast_1d(np.asarray(scale, dtype=float))
    return [float(s[0])] * 3 if s.size == 1 else [float(v) for v in s[:3]]


def _visual_color(visual: Any, materials: dict[str, Any]) -> tuple[float, float, float, float] | None:
    mat = visual.material
    if mat is None:
        return None
    color = mat.color
    if color is None and mat.name:
        named = materials.get(mat.name)
        color = named.color if named is not None else None
    if color is None:
        return None
    rgba = [float(v) for v in np.asarray(color.rgba, dtype=float).ravel()[:4]]
    if len(rgba) != 4 or not all(math.isfinite(v) for v in rgba):
        return None
    return (rgba[0], rgba[1], rgba[2], rgba[3])


def _read_urdf(urdf: str | os.PathLike[str]) -> tuple[bytes, str, Path | None]:
    """(XML bytes, source for messages, the file's folder or None) of a URDF path or URDF text."""
    if isinstance(urdf, str) and urdf.lstrip().startswith("<"):
        return urdf.encode("utf-8"), "<xml>", None
    path = Path(urdf)
    if not path.is_file():
        raise URDFFileNotFound(str(urdf))
    try:
        return path.read_bytes(), repr(str(path)), path.resolve().parent
    except OSError as e:
        raise MalformedURDF(repr(str(path)), f"cannot read the file: {e}") from e


def mesh_scene(
    urdf: str | os.PathLike[str],
    *,
    base_dir: str | os.PathLike[str] | None = None,
    package_dirs: Sequence[str | os.PathLike[str]] = (),
    stamp_ns: int = 0,
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> MeshScene | None:
    """The mesh visuals of a URDF as one ``foxglove.SceneUpdate`` with the meshes embedded.

    Args:
        urdf: a URDF file, or URDF text (a string starting with ``<``).
        base_dir: the folder relative mesh paths are taken from (default: the URDF file's folder; the current
            directory for URDF text).
        package_dirs: folders holding ROS packages (or being one), searched for ``package://`` before
            ``$ROS_PACKAGE_PATH`` (see :func:`resolve_mesh_filename`).
        stamp_ns: the entities' timestamp [ns] (the log time the message is written at).
        max_bytes: at most this many embedded mesh bytes (before base64); meshes past it are left out with a
            warning.

    Returns:
        None when the URDF has no mesh visual; else a :class:`MeshScene` whose ``count`` may be 0 when no mesh
        could be loaded (``warnings`` say why).

    Raises:
        InvalidParameter: ``stamp_ns`` or ``max_bytes`` is not an integer >= 0.
        URDFFileNotFound: ``urdf`` is neither URDF text nor an existing file.
        MalformedURDF: the URDF cannot be parsed.
    """
    for name, value in (("stamp_ns", stamp_ns), ("max_bytes", max_bytes)):
        if not (isinstance(value, int | np.integer) and not isinstance(value, bool) and value >= 0):
            raise InvalidParameter(name, value, "an integer >= 0")
    xml, source, folder = _read_urdf(urdf)
    root = urdf_tree(xml, source)
    if root.find("link/visual/geometry/mesh") is None:
        return None  # before importing yourdfpy and trimesh, which take seconds
    import yourdfpy

    try:
        robot = yourdfpy.URDF.load(io.BytesIO(xml), build_scene_graph=False, build_collision_scene_graph=False,
                                   load_meshes=False, load_collision_meshes=False).robot
    except Exception as e:  # yourdfpy raises bare KeyError/IndexError/ValueError on incomplete elements
        raise MalformedURDF(source, f"yourdfpy cannot read its visuals: {type(e).__name__}: {e}") from e
    base = Path(base_dir) if base_dir is not None else (folder if folder is not None else Path.cwd())
    dirs = [Path(d) for d in package_dirs]
    materials = {m.name: m for m in robot.materials if m is not None and m.name}
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)

    entities: list[dict[str, Any]] = []
    models: list[MeshModel] = []
    warnings: list[str] = []
    cache: dict[Path, tuple[bytes, str, int, int]] = {}
    embedded = 0
    for link in robot.links:
        for index, visual in enumerate(link.visuals):
            mesh = visual.geometry.mesh if visual.geometry is not None else None
            if mesh is None:
                continue  # box, cylinder, sphere: the URDF layer draws them
            what = f"mesh {mesh.filename!r} of link {link.name!r}"
            path = resolve_mesh_filename(mesh.filename or "", base_dir=base, package_dirs=dirs)
            if path is None:
                warnings.append(f"{what} not found ({_searched(mesh.filename or '', base.resolve(), dirs)}): "
                                "the link is drawn without it")
                continue
            origin = np.eye(4) if visual.origin is None else np.asarray(visual.origin, dtype=float)
            scale = _scale(mesh.scale)
            if not (np.isfinite(origin).all() and all(math.isfinite(s) for s in scale)):
                warnings.append(f"{what} has a non-finite <origin> or scale: the link is drawn without it")
                continue
            if path not in cache:
                try:
                    data, n_vertices, n_faces = _glb(path)
                except Exception as e:  # trimesh raises many kinds on files it cannot read
                    hint = " (COLLADA needs pycollada: pip install pycollada)" if (
                        path.suffix.lower() == ".dae" and "collada" in str(e).lower()) else ""
                    warnings.append(f"{what} ({str(path)!r}) could not be read: {type(e).__name__}: {e}{hint}; "
                                    "the link is drawn without it")
                    continue
                cache[path] = (data, base64.b64encode(data).decode("ascii"), n_vertices, n_faces)
            data, text, n_vertices, n_faces = cache[path]
            if embedded + len(data) > max_bytes:
                warnings.append(f"{what} ({len(data)} bytes) left out: the embedded meshes would pass "
                                f"max_bytes = {max_bytes}")
                continue
            embedded += len(data)
            color = _visual_color(visual, materials)
            own = path.suffix.lower() in _OWN_MATERIALS
            r, g, b, a = color if color is not None else _DEFAULT_COLOR
            entity_id = f"{link.name}/visual/{index}"
            model = {
                "pose": {"position": {"x": float(origin[0, 3]), "y": float(origin[1, 3]), "z": float(origin[2, 3])},
                         "orientation": dict(zip("xyzw", _quaternion_xyzw(origin), strict=True))},
                "scale": {"x": scale[0], "y": scale[1], "z": scale[2]},
                "color": {"r": r, "g": g, "b": b, "a": a},
                "override_color": not own,
                "url": "",
                "media_type": GLB_MEDIA_TYPE,
                "data": text,
            }
            entity: dict[str, Any] = {
                "timestamp": {"sec": sec, "nsec": nsec},
                "frame_id": link.name,
                "id": entity_id,
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": True,
                "metadata": [{"key": "mesh", "value": str(mesh.filename)}],
            }
            entity.update({name: [] for name in _PRIMITIVE_ARRAYS})
            entity["models"] = [model]
            entities.append(entity)
            models.append(MeshModel(link=link.name, entity_id=entity_id, filename=str(mesh.filename), path=path,
                                    media_type=GLB_MEDIA_TYPE, vertices=n_vertices, faces=n_faces, size=len(data)))
    return MeshScene(update={"deletions": [], "entities": entities}, models=tuple(models),
                     warnings=tuple(warnings))


def arm_mesh_scene(arm: PlanarArm, stamp_ns: int = 0) -> tuple[dict[str, Any] | None, list[str]]:
    """The arm's URDF mesh visuals as one ``foxglove.SceneUpdate`` message (None without any that loads), and the
    warnings about those left out. A visual never fails a run: an unreadable URDF is one more warning."""
    if arm.urdf is None:
        return None, []
    base = arm.urdf_path.parent if arm.urdf_path is not None else None
    try:
        scene = mesh_scene(arm.urdf, base_dir=base, stamp_ns=stamp_ns)
    except ComanipError as e:
        return None, [f"the URDF's mesh visuals are not embedded: {e}"]
    if scene is None:
        return None, []
    return (scene.update if scene.count else None), list(scene.warnings)
