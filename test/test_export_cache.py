"""The export cache heals: damaged files are found, moved aside and exported again.

One real export (the compact network at 64×96, 1 iteration, no PGCP, standard upsampling)
is made per module and copied into each test's cache; the lookup logic alone is tested with
a stand-in export that writes a few bytes.
"""

import json
import logging
import shutil
import sys
import time
from unittest import mock

import numpy as np
import pytest

from wave_stereo_ros.inference import StereoEngine
from wave_stereo_ros.inference import export as export_module
from wave_stereo_ros.inference.export import (
    NetworkSettings,
    cached_export,
    file_sha256,
    metadata_path,
)
from wave_stereo_ros.model import WaveStereo, fill_deterministic, variant_config

RUN = dict(iterations=1, pgcp_every=0, upsample_mode="standard")
SETTINGS = NetworkSettings(64, 96, **RUN)
NAME = SETTINGS.name()
BACKENDS = ("onnxruntime", "openvino")


@pytest.fixture(scope="module")
def model():
    return fill_deterministic(WaveStereo(variant_config("compact"))).eval()


@pytest.fixture(scope="module")
def pair():
    left = np.random.default_rng(0).integers(0, 256, (64, 96, 3), dtype=np.uint8)
    return left, np.roll(left, -3, axis=1)


def _engine(model, backend, cache):
    return StereoEngine.from_model(model, device="cpu", backend=backend, precision="fp32",
                                   cache_dir=str(cache), **RUN)


@pytest.fixture(scope="module")
def pristine(model, pair, tmp_path_factory):
    """Return a cache with one intact export (and OpenVINO's blob), each backend's result."""
    cache = tmp_path_factory.mktemp("pristine")
    results = {name: _engine(model, name, cache).infer(*pair).disparity for name in BACKENDS}
    return cache, results


def _cached_model(cache):
    (path,) = (cache / "onnx").glob(f"*/{NAME}.onnx")
    return path


def test_metadata_records_the_models_size_and_sha256_and_results_match_torch(
        model, pair, pristine):
    cache, results = pristine
    path = _cached_model(cache)
    info = json.loads(metadata_path(path).read_text())
    assert info["model_bytes"] == path.stat().st_size > 1_000_000
    assert info["model_sha256"] == file_sha256(path)
    reference = StereoEngine.from_model(model, device="cpu", backend="torch", precision="fp32",
                                        **RUN).infer(*pair).disparity
    assert reference.std() > 0.1  # a real disparity map, so the comparisons below mean something
    for name in BACKENDS:
        np.testing.assert_allclose(results[name], reference, rtol=0, atol=1e-3)


def _truncate(path):
    path.write_bytes(path.read_bytes()[:path.stat().st_size // 3])


def _overwrite(path):
    path.write_bytes(np.random.default_rng(1).bytes(path.stat().st_size))


def _overwrite_and_match_metadata(path):
    _overwrite(path)
    info = json.loads(metadata_path(path).read_text())
    metadata_path(path).write_text(json.dumps({**info, "model_sha256": file_sha256(path)}))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("damage, found_by", [
    (_truncate, "its metadata says"),
    (_overwrite, "does not match the sha256"),
    (_overwrite_and_match_metadata, "could not load"),
], ids=["truncated", "overwritten", "unparsable-with-matching-hash"])
def test_a_damaged_cached_model_is_moved_aside_exported_again_and_served(
        backend, damage, found_by, model, pair, pristine, tmp_path, caplog):
    cache = tmp_path / "cache"
    shutil.copytree(pristine[0], cache)
    path = _cached_model(cache)
    damage(path)
    damaged = path.read_bytes()
    caplog.set_level(logging.WARNING)
    engine = _engine(model, backend, cache)
    result = engine.infer(*pair)
    np.testing.assert_allclose(result.disparity, pristine[1][backend], rtol=0, atol=1e-5)
    assert engine._backend.exports == 1
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any(str(path) in text and found_by in text for text in warnings), warnings
    (aside,) = path.parent.glob(f"{NAME}.onnx.damaged-*")
    assert aside.read_bytes() == damaged
    assert aside.with_name(aside.name.replace(".onnx.", ".json.")).is_file()
    assert json.loads(metadata_path(path).read_text())["model_sha256"] == file_sha256(path)


def _stand_in_export(model, path, settings, digest, **metadata):
    path.write_bytes(b"a fresh export")
    info = {"model_bytes": path.stat().st_size, "model_sha256": file_sha256(path)}
    metadata_path(path).write_text(json.dumps(info))
    return info


DIGEST = "ab" * 32


def _lookup(root, rejected=None):
    with mock.patch.object(export_module, "export_onnx", side_effect=_stand_in_export) as spy:
        cached = cached_export(None, SETTINGS, root, weights_sha256=DIGEST, rejected=rejected)
    return cached, spy.call_count


@pytest.mark.parametrize("model_file, metadata, problem", [
    (b"old model", '{"format": "wave_stereo_ros.onnx/1"}', "has unusable metadata (KeyError"),
    (b"old model", '{"model_bytes": 9, "model_sh', "has unusable metadata (JSONDecodeError"),
    (b"old model", None, "has no metadata"),
    (None, '{"model_bytes": 9, "model_sha256": "00"}', "is missing beside its metadata"),
], ids=["metadata-from-an-older-cache", "metadata-cut-short", "no-metadata", "no-model"])
def test_a_model_without_a_matching_metadata_pair_is_exported_again(
        model_file, metadata, problem, tmp_path, caplog):
    path = tmp_path / "onnx" / DIGEST[:16] / f"{NAME}.onnx"
    path.parent.mkdir(parents=True)
    for target, content in ((path, model_file), (metadata_path(path), metadata)):
        if content is not None:
            target.write_bytes(content if isinstance(content, bytes) else content.encode())
    caplog.set_level(logging.WARNING)
    assert _lookup(tmp_path) == ((path, True, file_sha256(path)), 1)
    assert path.read_bytes() == b"a fresh export"
    assert any(r.getMessage().startswith(f"cached model {path} {problem}")
               for r in caplog.records if r.levelno == logging.WARNING), caplog.text
    aside = {p.name.split(".damaged-")[0]: p.read_bytes()
             for p in path.parent.glob("*.damaged-*")}
    kept = {f"{NAME}.onnx": model_file, f"{NAME}.json": metadata and metadata.encode()}
    assert aside == {name: content for name, content in kept.items() if content is not None}
    assert _lookup(tmp_path) == ((path, False, file_sha256(path)), 0)  # now trusted
    assert sorted(p.name for p in path.parent.iterdir() if ".damaged-" not in p.name) == [
        f"{NAME}.json", f"{NAME}.lock", f"{NAME}.onnx"]  # no partial files left


def test_only_the_latest_damaged_pair_is_kept(tmp_path):
    first, _ = _lookup(tmp_path)
    for damage in (b"first damage", b"second damage"):
        first.path.write_bytes(damage)
        assert _lookup(tmp_path)[1] == 1
    aside = sorted(first.path.parent.glob("*.damaged-*"))
    assert [p.name.split(".damaged-")[0] for p in aside] == [f"{NAME}.json", f"{NAME}.onnx"]
    assert aside[1].read_bytes() == b"second damage"


def test_a_rejected_model_is_replaced_unless_another_process_replaced_it_already(tmp_path):
    first, _ = _lookup(tmp_path)
    assert _lookup(tmp_path, rejected="0" * 64) == ((first.path, False, first.sha256), 0)
    assert _lookup(tmp_path, rejected=first.sha256)[1] == 1
    assert len(list(first.path.parent.glob(f"{NAME}.onnx.damaged-*"))) == 1


def test_a_model_the_runtime_rejects_twice_is_an_error_naming_the_file_and_the_fix(
        model, pair, tmp_path):
    engine = _engine(model, "onnxruntime", tmp_path)
    with mock.patch.object(export_module, "export_onnx", side_effect=_stand_in_export), \
            pytest.raises(RuntimeError) as raised:
        engine.infer(*pair)  # the stand-in writes bytes no runtime can parse, both times
    path = _cached_model(tmp_path)
    assert str(raised.value).startswith(f"OnnxRuntimeBackend cannot load {path} even after "
                                        f"exporting it again: [ONNXRuntimeError]")
    assert f"delete {tmp_path} and restart" in str(raised.value)
    assert engine._backend.exports == 2
    assert len(list(path.parent.glob(f"{NAME}.onnx.damaged-*"))) == 1


EXPORTER = """
import sys, time
from pathlib import Path
from wave_stereo_ros.inference.export import NetworkSettings, cached_export
from wave_stereo_ros.model import WaveStereo, fill_deterministic, variant_config

root, me = Path(sys.argv[1]), sys.argv[2]
model = fill_deterministic(WaveStereo(variant_config("compact"))).eval()
(root / f"ready-{me}").touch()
while not (root / "go").exists():
    time.sleep(0.01)
settings = NetworkSettings(64, 96, iterations=1, pgcp_every=0, upsample_mode="standard")
cached = cached_export(model, settings, root)
print("RESULT", cached.exported, cached.sha256, flush=True)
"""


def test_two_processes_exporting_at_once_share_one_consistent_export(tmp_path, spawn):
    import onnxruntime

    root = tmp_path / "cache"
    root.mkdir()
    children = [spawn([sys.executable, "-c", EXPORTER, root, i], name=f"exporter{i}")
                for i in range(2)]
    deadline = time.monotonic() + 120
    while len(list(root.glob("ready-*"))) < 2:
        assert time.monotonic() < deadline and all(c.process.poll() is None for c in children), \
            [c.output() for c in children]
        time.sleep(0.05)
    (root / "go").touch()  # both call cached_export within milliseconds of each other
    results = []
    for child in children:
        assert child.wait(300) == 0, child.output()
        (line,) = [t for t in child.output().splitlines() if t.startswith("RESULT ")]
        results.append(line.split()[1:])
    assert sorted(exported for exported, _ in results) == ["False", "True"]  # one waited
    path = _cached_model(root)
    assert {sha256 for _, sha256 in results} == {file_sha256(path)}
    assert json.loads(metadata_path(path).read_text())["model_sha256"] == file_sha256(path)
    assert sorted(p.name for p in path.parent.iterdir()) == [
        f"{NAME}.json", f"{NAME}.lock", f"{NAME}.onnx"]
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    image = np.zeros((1, 64, 96, 3), np.uint8)
    disparity = session.run(["disparity"], {"left": image, "right": image})[0]
    assert disparity.shape == (1, 1, 64, 96) and np.isfinite(disparity).all()


def test_the_cuda_fp16_copy_is_converted_once_and_leaves_no_partial_file(pristine, tmp_path):
    import onnx
    from onnx import TensorProto

    from wave_stereo_ros.inference.backends import OnnxRuntimeBackend
    source = tmp_path / f"{NAME}.onnx"
    shutil.copyfile(_cached_model(pristine[0]), source)
    copy = OnnxRuntimeBackend._fp16_copy(source)
    assert copy == tmp_path / f"{NAME}.fp16.onnx"
    graph, original = onnx.load(str(copy)).graph, onnx.load(str(source)).graph
    assert {t.data_type for t in graph.initializer if t.dims} >= {TensorProto.FLOAT16}
    assert [i.type for i in graph.input] == [i.type for i in original.input]  # keep_io_types
    assert sorted(p.name for p in tmp_path.iterdir()) == [copy.name, source.name]
    written = copy.stat().st_mtime_ns
    assert OnnxRuntimeBackend._fp16_copy(source) == copy
    assert copy.stat().st_mtime_ns == written  # the second engine reuses the file


def test_tensorrt_engines_live_beside_their_model_and_go_when_it_is_damaged(
        model, tmp_path, monkeypatch):
    # No GPU here: onnxruntime is made to list TensorRT, which the constructor only checks.
    import onnxruntime

    from wave_stereo_ros.inference.backends import OnnxRuntimeBackend
    monkeypatch.setattr(onnxruntime, "get_available_providers",
                        lambda: ["TensorrtExecutionProvider", "CPUExecutionProvider"])
    backend = OnnxRuntimeBackend(model, tmp_path, "tensorrt:1", "fp16", threads=2)
    damaged, other = tmp_path / "a" / f"{NAME}.onnx", tmp_path / "b" / f"{NAME}.onnx"
    options = backend.provider_options(damaged)
    assert options == {"device_id": "1", "trt_fp16_enable": "True",
                       "trt_engine_cache_enable": "True",
                       "trt_engine_cache_path": str(damaged.with_name(f"{NAME}.tensorrt")),
                       "trt_engine_cache_prefix": "fp16"}
    for path in (damaged, other):  # each with an engine, and a model of its own
        engines = path.with_name(f"{NAME}.tensorrt")
        engines.mkdir(parents=True)
        (engines / "fp16_TRTKernel_graph_1_sm86.engine").write_bytes(b"engine")
        path.write_bytes(b"model")
    damaged.with_name(f"{NAME}.fp16.onnx").write_bytes(b"CUDA fp16 copy")
    backend.discard_compiled(damaged)
    assert sorted(p.name for p in damaged.parent.iterdir()) == [f"{NAME}.onnx"]
    assert [p.name for p in other.with_name(f"{NAME}.tensorrt").iterdir()] == [
        "fp16_TRTKernel_graph_1_sm86.engine"]  # another model's engines are kept
    assert OnnxRuntimeBackend(model, tmp_path, "cpu", "fp32", 2).provider_options(damaged) == {}
