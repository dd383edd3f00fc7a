"""Fuzzing submission JSON and RLE (hypothesis): whatever the bytes, the validator and the evaluator
either score or raise one CoquadError, never another exception (issue 18). Bounded: a fixed number
of examples, derandomised so that CI runs the same inputs each time."""

import contextlib
import copy
import json

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from coquad.dataset import Dataset  # noqa: E402
from coquad.errors import CoquadError  # noqa: E402
from coquad.evaluate import Evaluator  # noqa: E402
from coquad.io import dumps_json, parse_json_text, rle_to_coco  # noqa: E402
from coquad.sanity import reference_submission  # noqa: E402
from coquad.submission import load_submission, validate_submission  # noqa: E402

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

numbers = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 0.5, 1e300, -1e-300, 2**32, 2**63]),
)
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=12))
json_values = st.recursive(
    scalars,
    lambda kids: st.one_of(st.lists(kids, max_size=5), st.dictionaries(st.text(max_size=8), kids, max_size=5)),
    max_leaves=20,
)
# the characters a compressed RLE string is made of, and some that it is not
rle_strings = st.text(alphabet=st.characters(min_codepoint=40, max_codepoint=115), max_size=40)
rle_objects = st.fixed_dictionaries(
    {
        "size": st.one_of(
            st.lists(st.integers(min_value=-3, max_value=70), min_size=2, max_size=2),
            json_values,
        ),
        "counts": st.one_of(rle_strings, st.lists(st.integers(min_value=-5, max_value=5000), max_size=12), json_values),
    }
)


@FUZZ
@given(rle=st.one_of(rle_objects, json_values))
def test_rle_decoding_never_raises_anything_else(rle):
    from pycocotools import mask as mask_utils

    try:
        coco = rle_to_coco(rle, "fuzz")
    except CoquadError:
        return
    h, w = coco["size"]
    m = mask_utils.decode(coco)  # what the evaluator does next must work on whatever was accepted
    assert m.shape == (h, w) and int(mask_utils.area(coco)) == int(m.sum()) <= h * w


@FUZZ
@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=200)))
def test_json_parsing_never_raises_anything_else(text):
    with contextlib.suppress(CoquadError):
        parse_json_text(text, "fuzz")


def _paths(obj, prefix=()):
    """Every place in a JSON tree (dict keys and list indices), the root included."""
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:3]):
            yield from _paths(v, (*prefix, i))


@pytest.fixture(scope="module")
def fuzz_base(toy_root, tmp_path_factory):
    sub = reference_submission(toy_root, tmp_path_factory.mktemp("fuzz") / "sub", "perturbed")
    obj = json.loads((sub / "submission.json").read_text())
    # one scene keeps each example fast; its referring settings trimmed to two queries
    obj["scenes"] = {"sim/T0": obj["scenes"]["sim/T0"]}
    for s, preds in obj["scenes"]["sim/T0"]["referring"].items():
        obj["scenes"]["sim/T0"]["referring"][s] = dict(list(preds.items())[:2])
    return obj, sorted(_paths(obj), key=repr)


@FUZZ
@given(data=st.data())
def test_submission_json_never_raises_anything_else(data, fuzz_base, toy_root, tmp_path):
    base, paths = fuzz_base
    obj = copy.deepcopy(base)
    for _ in range(data.draw(st.integers(min_value=1, max_value=3), label="edits")):
        path = data.draw(st.sampled_from(paths), label="path")
        value = data.draw(json_values, label="value")
        if not path:
            obj = value
            break
        parent = obj
        try:
            for p in path[:-1]:
                parent = parent[p]
            if data.draw(st.booleans(), label="delete") and isinstance(parent, dict):
                parent.pop(path[-1], None)
            else:
                parent[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue  # an earlier edit removed this place
    d = tmp_path / f"s{np.random.default_rng().integers(1 << 30)}"
    d.mkdir()
    # json.dumps writes NaN and huge integers as a careless writer would
    (d / "submission.json").write_text(json.dumps(obj))
    ds = Dataset(toy_root)
    with contextlib.suppress(CoquadError), load_submission(d) as sub:
        validate_submission(sub, ds, ["sim/T0"])
        ev = Evaluator(ds, sub, ["sim/T0"])
        ev.load().evaluate()
        dumps_json(ev.accumulate())
