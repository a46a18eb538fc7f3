"""Fast unit tests of `punctures.pipeline.state_files` for `make mutation`: each reader of
a models folder's files against files written here (by the writers and by safetensors
and zipfile directly), so a mutant costs an interpreter start, not a training run (the
end-to-end refusals through `evaluate` are in test_model_state.py)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import save_file
from safetensors.torch import save_file as save_torch
from sklearn.linear_model import LogisticRegression
from sklearn.preprocessing import StandardScaler

from punctures.errors import InvalidInput
from punctures.pipeline import state_files as sf


def test_json_is_written_whole_and_read_back(tmp_path: Path) -> None:
    path = tmp_path / "card.json"
    sf.write_json(path, {"b": 1, "a": [1.5, "x"]})
    text = path.read_text()
    assert text == json.dumps({"b": 1, "a": [1.5, "x"]}, indent=2) + "\n"
    assert sf.read_json(path) == {"b": 1, "a": [1.5, "x"]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["card.json"]


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (None, "missing; is this a folder written by `punctures train`"),
        (b"{not json", "is not valid JSON"),
        (b"\xff\xfe", "is not valid JSON"),
        (b"[1, 2]", "is not a JSON object"),
        (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
    ],
)
def test_a_bad_json_file_is_one_clear_error(
    tmp_path: Path, content: bytes | None, match: str
) -> None:
    path = tmp_path / "card.json"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InvalidInput, match=match) as e:
        sf.read_json(path)
    assert e.value.field == str(path)


def test_arrays_are_stored_as_float64_and_read_back(tmp_path: Path) -> None:
    path = tmp_path / "state.safetensors"
    sf.save_arrays(path, {"coef": np.arange(6, dtype=np.int32).reshape(2, 3)[:, ::2]})
    got = sf.load_arrays(path, ["coef"])
    assert got["coef"].dtype == np.float64
    np.testing.assert_array_equal(got["coef"], [[0.0, 2.0], [3.0, 5.0]])
    assert list(sf.load_arrays(path)) == ["coef"]


def test_missing_foreign_and_incomplete_array_files_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "state.safetensors"
    with pytest.raises(InvalidInput, match="missing from the models folder"):
        sf.load_arrays(path)
    path.write_bytes(b"\x80\x04K\x01.")  # a pickle
    with pytest.raises(InvalidInput, match="is not a safetensors file"):
        sf.load_arrays(path)
    save_file({"a": np.zeros(2)}, str(path))
    with pytest.raises(InvalidInput, match=r"lacks b, c; retrain the models"):
        sf.load_arrays(path, ["a", "b", "c"])


@pytest.mark.parametrize(
    ("array", "match"),
    [
        (np.zeros(3, dtype=np.int32), "x is int32, the models store float64"),
        (np.zeros(3, dtype=np.float32), "x is float32, the models store float64"),
        (np.array([0.0, np.nan]), "x holds NaN or infinite values"),
        (np.array([np.inf, 0.0]), "x holds NaN or infinite values"),
        (np.array([[1.0], [-np.inf]]), "x holds NaN or infinite values"),
    ],
)
def test_arrays_not_float64_or_not_finite_are_refused(
    tmp_path: Path, array: np.ndarray, match: str
) -> None:
    path = tmp_path / "state.safetensors"
    save_file({"ok": np.ones(2), "x": array}, str(path))
    with pytest.raises(InvalidInput, match=match) as e:
        sf.load_arrays(path)
    assert e.value.field == str(path)


def test_shapes_are_checked_with_any_length_where_asked(tmp_path: Path) -> None:
    arrays = {"coef": np.zeros((3, 5)), "b": np.zeros(5), "s": np.float64(1.0)}
    sf.check_shapes(tmp_path, arrays, {"coef": (3, 5), "b": (5,), "s": ()})
    sf.check_shapes(tmp_path, arrays, {"coef": (-1, 5), "b": (-1,)})
    sf.check_shapes(tmp_path, arrays, {})
    for shapes, want in [
        ({"coef": (5, 3)}, r"coef has shape \(3, 5\), the model needs \(5, 3\)"),
        ({"coef": (-1, 4)}, r"coef has shape \(3, 5\), the model needs \(any, 4\)"),
        ({"coef": (3, 5, 1)}, r"the model needs \(3, 5, 1\)"),
        ({"b": (5, 1)}, r"b has shape \(5,\)"),
        ({"b": ()}, r"b has shape \(5,\), the model needs \(\)"),
        ({"s": (1,)}, r"s has shape \(\), the model needs \(1\)"),
        ({"coef": (3, 5), "b": (4,)}, r"b has shape \(5,\), the model needs \(4\); retrain"),
    ]:
        with pytest.raises(InvalidInput, match=want):
            sf.check_shapes(tmp_path, arrays, shapes)


def test_tensors_are_read_back_and_checked(tmp_path: Path) -> None:
    path = tmp_path / "ae.safetensors"
    w = torch.arange(6, dtype=torch.float64).reshape(2, 3).t()  # not contiguous
    sf.save_tensors(path, {"w": w})
    got = sf.load_tensors(path)
    assert torch.equal(got["w"], w) and got["w"].dtype == torch.float64
    with pytest.raises(InvalidInput, match="missing from the models folder"):
        sf.load_tensors(tmp_path / "none.safetensors")
    (tmp_path / "bad.safetensors").write_bytes(b"PK\x03\x04 a zip")
    with pytest.raises(InvalidInput, match="is not a safetensors file"):
        sf.load_tensors(tmp_path / "bad.safetensors")
    for tensor, match in [
        (torch.zeros(2, dtype=torch.float32), "w is float32, the models store float64"),
        (torch.zeros(2, dtype=torch.int64), "w is int64"),
        (torch.tensor([1.0, float("nan")], dtype=torch.float64), "w holds NaN or infinite"),
        (torch.tensor([float("-inf")], dtype=torch.float64), "w holds NaN or infinite"),
    ]:
        save_torch({"ok": torch.ones(1, dtype=torch.float64), "w": tensor}, str(path))
        with pytest.raises(InvalidInput, match=match):
            sf.load_tensors(path)


def _fitted() -> StandardScaler:
    return StandardScaler().fit(np.array([[0.0, 1.0], [2.0, 5.0], [4.0, 0.0]]))


def test_a_skops_file_depends_on_the_model_alone(tmp_path: Path) -> None:
    a, b = tmp_path / "a.skops", tmp_path / "b.skops"
    first, second = _fitted(), _fitted()
    sf.save_skops(a, first)
    sf.save_skops(b, second)  # another object, other addresses: the same bytes
    assert a.read_bytes() == b.read_bytes()
    with zipfile.ZipFile(a) as z:
        names = z.namelist()
        assert names[-1] == "schema.json"
        npys = [n for n in names if n.endswith(".npy")]
        assert npys == sorted(npys, key=lambda n: (len(n), n)) and npys
        assert {int(n.removesuffix(".npy")) for n in npys} <= set(range(1, len(names) + 10))
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in z.infolist())
        assert all(i.compress_type == zipfile.ZIP_STORED for i in z.infolist())
        ids = [
            int(x)
            for x in __import__("re").findall(r'"__id__": (\d+)', z.read("schema.json").decode())
        ]
        assert ids and min(ids) == 1
    back = sf.load_skops(a, [])
    np.testing.assert_array_equal(back.mean_, first.mean_)
    np.testing.assert_array_equal(back.scale_, first.scale_)
    assert not list(tmp_path.glob("*.tmp"))


def test_a_skops_file_with_an_untrusted_type_or_no_zip_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "m.skops"
    with pytest.raises(InvalidInput, match="missing from the models folder"):
        sf.load_skops(path, [])
    path.write_bytes(b"\x80\x04K\x01.")
    with pytest.raises(InvalidInput, match="is not a skops model file"):
        sf.load_skops(path, [])
    model = LogisticRegression().fit(np.array([[0.0], [1.0], [2.0], [3.0]]), [0, 0, 1, 1])
    sf.save_skops(path, model)
    import skops.io as sio

    untrusted = sio.get_untrusted_types(file=path)
    if untrusted:
        with pytest.raises(InvalidInput, match="contains types this toolkit does not trust"):
            sf.load_skops(path, [])
    back = sf.load_skops(path, untrusted)
    np.testing.assert_array_equal(back.coef_, model.coef_)
