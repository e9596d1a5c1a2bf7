"""Issue 26: compressed run logs read by third-party decoders, message for message (mcap-ros2-support; Foxglove's
TypeScript decoders when tools/mcap_js_check is installed)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cosim.log.reader import read_messages
from cosim.log.recover import recover_log
from tests._synthetic_log import synthetic_log

ROOT = Path(__file__).resolve().parent.parent
JS_CHECK = ROOT / "tools" / "mcap_js_check"


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """0.6 s at 1 kHz with each chunk compression, a cut copy of the zstd one and its recovery."""
    d = tmp_path_factory.mktemp("third-party")
    out = {}
    for comp in ("zstd", "lz4", ""):
        out[comp or "none"] = p = d / f"log-{comp or 'none'}.mcap"
        synthetic_log(p, 0.6, 1000.0, compression=comp)
    data = out["zstd"].read_bytes()
    out["cut"] = d / "cut.mcap"
    out["cut"].write_bytes(data[: len(data) * 3 // 4])
    out["recovered"] = d / "recovered.mcap"
    recover_log(out["cut"], out["recovered"])
    return out


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (bytes, bytearray, memoryview)):
        return bytes(v)
    if isinstance(v, list):
        return [float(x) for x in v]
    return v


@pytest.mark.parametrize("name", ["zstd", "lz4", "none", "recovered"])
def test_mcap_ros2_support_decodes_every_message_as_our_reader_does(logs, name):
    """Oracle: our schema-driven decoder. mcap-ros2-support (PyPI) decodes the same values, field by field."""
    mcap_ros2 = pytest.importorskip("mcap_ros2.decoder", reason="mcap-ros2-support is not installed "
                                    "(pip install mcap-ros2-support; it is in the dev extra)")
    from mcap.reader import make_reader

    ours = [(m.topic, m.log_time_s, {k: _plain(v) for k, v in m.data.items()}) for m in read_messages(logs[name])]
    theirs = []
    with open(logs[name], "rb") as fh:
        reader = make_reader(fh, decoder_factories=[mcap_ros2.DecoderFactory()])
        for _s, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            theirs.append((channel.topic, message.log_time / 1e9, decoded))
    assert len(theirs) == len(ours) > 2000
    for (t_ours, time_ours, d_ours), (t_theirs, time_theirs, d_theirs) in zip(ours, theirs, strict=True):
        assert (t_ours, time_ours) == (t_theirs, time_theirs)
        assert {k: _plain(getattr(d_theirs, k)) for k in d_ours} == d_ours, t_ours


@pytest.mark.skipif(shutil.which("node") is None or not (JS_CHECK / "node_modules").is_dir(),
                    reason="needs node and `npm install --prefix tools/mcap_js_check` (Foxglove's @mcap/core, "
                           "@foxglove/wasm-zstd, wasm-lz4, rosmsg2-serialization)")
def test_foxglove_typescript_decoders_read_compressed_cut_and_recovered_logs(logs):
    """Oracle: our reader's counts, time span and sums of decoded fields, against @mcap/core's indexed reader
    (its stream reader for the cut file, as Foxglove falls back to) with the wasm zstd/lz4 decompressors."""
    names = ["zstd", "lz4", "none", "cut", "recovered"]
    r = subprocess.run(["node", str(JS_CHECK / "check.js"), *(str(logs[n]) for n in names)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for name, line in zip(names, r.stdout.strip().splitlines(), strict=True):
        got = json.loads(line)
        assert "error" not in got, got
        msgs = list(read_messages(logs[name]))
        counts: dict[str, int] = {}
        for m in msgs:
            counts[m.topic] = counts.get(m.topic, 0) + 1
        assert got["counts"] == counts, name
        assert got["reader"] == ("stream" if name == "cut" else "indexed")
        assert int(got["first"]) == round(msgs[0].log_time_s * 1e9)
        assert int(got["last"]) == round(max(m.log_time_s for m in msgs) * 1e9)
        assert got["plant_t_sum"] == pytest.approx(sum(m.data["t"] for m in msgs if m.topic == "/plant"))
        assert got["can_byte_sum"] == sum(sum(m.data["data"]) for m in msgs if m.topic == "/can")
