"""Logs conform to the schemas they name: every message of a ``foxglove.*`` channel validates against Foxglove's
published JSON schemas (``@foxglove/schemas`` 2.1.0, vendored in ``tests/schemas/``), and the schemas comanip
embeds say the same as the published ones (same properties, types, required fields, enumerations)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from comanip.data import penducobot_urdf
from comanip.log.schemas import SCHEMAS, viewer_rule_violations
from comanip.model import PlanarArm

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from test_log_writer import METRICS, SCENARIO, synthetic_recording, write_log  # noqa: E402

PUBLISHED = {name: json.loads((HERE / "schemas" / f"{name.split('.')[1]}.json").read_text())
             for name in ("foxglove.FrameTransforms", "foxglove.SceneUpdate", "foxglove.Log")}


def _published_validator(name: str) -> jsonschema.protocols.Validator:
    schema = PUBLISHED[name]
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    cls.check_schema(schema)
    return cls(schema)


def _foxglove_messages(path: Path) -> dict[str, list[tuple[str, dict]]]:
    """schema name -> (topic, decoded message) of every message on a channel whose schema is a foxglove.* one."""
    out: dict[str, list[tuple[str, dict]]] = {}
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            if schema is not None and schema.name.startswith("foxglove."):
                out.setdefault(schema.name, []).append((channel.topic, json.loads(msg.data)))
    return out


def _check_against_published(path: Path) -> dict[str, int]:
    found = _foxglove_messages(path)
    unknown = set(found) - set(PUBLISHED)
    assert not unknown, f"{sorted(unknown)}: vendor these published schemas too (tests/schemas/README.md)"
    counts = {}
    for name, msgs in found.items():
        validator = _published_validator(name)
        for topic, value in msgs:
            errors = sorted(validator.iter_errors(value), key=lambda e: list(e.absolute_path))
            assert not errors, f"{topic} ({name}): {errors[0].message} at {list(errors[0].absolute_path)}"
        counts[name] = len(msgs)
    return counts


@pytest.fixture(scope="module")
def synthetic_log(tmp_path_factory):
    arm = PlanarArm.from_urdf(penducobot_urdf())
    path = tmp_path_factory.mktemp("schemas") / "run.mcap"
    write_log(path, arm, synthetic_recording(arm, duration=2.0), scenario=SCENARIO, metrics=METRICS)
    return path


def test_every_foxglove_message_of_a_log_validates_against_the_published_schemas(synthetic_log):
    counts = _check_against_published(synthetic_log)
    assert counts["foxglove.FrameTransforms"] == 100 and counts["foxglove.SceneUpdate"] == 100
    assert counts["foxglove.Log"] >= 5


def test_a_simulated_run_validates_against_the_published_schemas(tmp_path):
    from comanip.scenario import load_scenario, paper_scenario_path
    from comanip.sim.simulate import simulate

    out = tmp_path / "paper.mcap"
    scenario = load_scenario(paper_scenario_path())
    simulate(scenario, out=out, duration=1.0, progress=False)
    counts = _check_against_published(out)
    assert counts["foxglove.FrameTransforms"] == counts["foxglove.SceneUpdate"] == round(scenario.run.tf_rate)


def test_the_published_scene_entity_requires_every_primitive_array():
    """The fact behind issue 12 item 6: a SceneEntity without its empty primitive arrays is invalid."""
    entity = {"timestamp": {"sec": 1, "nsec": 0}, "frame_id": "world", "id": "force",
              "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [], "arrows": []}
    validator = _published_validator("foxglove.SceneUpdate")
    missing = {e.message for e in validator.iter_errors({"deletions": [], "entities": [entity]})}
    for name in ("cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        assert f"'{name}' is a required property" in missing
    full = {**entity, **{k: [] for k in ("cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")}}
    assert not list(validator.iter_errors({"deletions": [], "entities": [full]}))


def _same(ours: dict, published: dict, where: str) -> None:
    """``ours`` says what ``published`` says: the same type (an enumeration of integer constants 0..k-1 as an
    integer in [0, k-1]), the same properties, at least its required fields, the same array items."""
    if "oneOf" in published:
        consts = sorted(c["const"] for c in published["oneOf"])
        assert consts == list(range(len(consts))), where
        assert (ours.get("type"), ours.get("minimum"), ours.get("maximum")) == ("integer", 0, len(consts) - 1), where
        return
    assert ours.get("type") == published.get("type"), where
    if "title" in published and published["title"].startswith("foxglove."):
        assert ours.get("title") == published["title"], where
    for key in ("minimum", "maximum"):
        if key in published:
            assert ours.get(key) == published[key], f"{where}.{key}"
    if published.get("type") == "object":
        assert set(ours.get("properties", {})) == set(published.get("properties", {})), where
        assert set(ours.get("required", [])) >= set(published.get("required", [])), where
        for name, sub in published.get("properties", {}).items():
            _same(ours["properties"][name], sub, f"{where}.{name}")
    elif published.get("type") == "array":
        _same(ours["items"], published["items"], f"{where}[]")


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_the_embedded_schemas_say_what_the_published_ones_say(name):
    ours = SCHEMAS[name]
    _same(ours, PUBLISHED[name], name)
    assert viewer_rule_violations(ours, name) == []
    # the published schemas use what the viewer rules keep out of comanip's own (oneOf): the check sees it
    assert viewer_rule_violations(PUBLISHED[name], name) or name == "foxglove.FrameTransforms"


def test_phase_and_state_codes_are_defined_once():
    from comanip.log import plot
    from comanip.otg.events import MotionState, Phase
    from comanip.sim import metrics

    # the codes the paper's automaton (Figures 2, 3) is recorded and logged with
    assert {p.name: int(p) for p in Phase} == {"STOP": 0, "RISE": 1, "CRUISE": 2, "FALL": 3}
    assert {m.name: int(m) for m in MotionState} == {"IMMOBILITY": 0, "MOTION": 1}
    assert all(p.state is (MotionState.MOTION if p in (Phase.RISE, Phase.CRUISE) else MotionState.IMMOBILITY)
               for p in Phase)
    assert (metrics.STOP, metrics.RISE, metrics.CRUISE, metrics.FALL) == tuple(Phase)
    assert (metrics.IMMOBILITY, metrics.MOTION) == tuple(MotionState)
    assert plot._PHASES == ("STOP", "RISE", "CRUISE", "FALL")
