"""Files against hostile or broken input: npz headers checked
before any data is read, bake values validated, the umask read without changing it, the thesis
quantizer's int8 limit, and the memory budget checked up front."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from tests.conftest import ROOT, run_cli
from viewer import assets, constants
from viewer.assets import read_npz, write_npz
from viewer.bake.bakefile import read_bake
from viewer.codec.codecfile import decoded_coeffs, encode_bake, expand, read_coeffs
from viewer.codec.quantize import QUANTIZERS, thesis_max_samples
from viewer.errors import UserError
from viewer.light import sample_phases, toward_sun


def synthetic_bake(n: int = 4, h: int = 8, w: int = 8, value: int = 128):
    """(meta, arrays) of a valid bake file of constant samples, without baking."""
    meta = {"format": constants.BAKE_FORMAT, "version": constants.BAKE_VERSION,
            "encoding": constants.SAMPLE_ENCODING, "N": n, "resolution": h}
    normal = np.zeros((h, w, 3), np.float32)
    normal[..., 2] = 1.0
    arrays = {
        "samples": np.full((n, h, w, 3), value, np.uint8),
        "phase": sample_phases(n).astype(np.float32),
        "toward_sun": toward_sun(sample_phases(n), constants.SUN_YAW_DEG).astype(np.float32),
        "position": np.zeros((h, w, 3), np.float32),
        "normal": normal,
        "mask": np.ones((h, w), bool),
        "sky_visibility": np.ones((h, w), np.float32),
        "uv": np.zeros((2, 3, 2), np.float32),
    }
    return meta, arrays


def write_member(zf: zipfile.ZipFile, key: str, header: dict, body_chunks=()) -> None:
    """A member with a hand-written .npy header and whatever body follows (possibly a lie)."""
    info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    with zf.open(info, "w", force_zip64=True) as fh:
        np.lib.format.write_array_header_1_0(fh, header)
        for chunk in body_chunks:
            fh.write(chunk)


def write_with(path, meta, arrays, replace: dict) -> None:
    """The npz of (meta, arrays) with some members replaced by hand-written ones:
    ``replace`` maps key -> (header dict, body chunks)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True) as zf:
        entries = {"meta": np.asarray(json.dumps(meta)), **arrays}
        for key, value in entries.items():
            if key in replace:
                write_member(zf, key, *replace[key])
            else:
                with zf.open(f"{key}.npy", "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, np.asarray(value), allow_pickle=False)


def run_python(code: str, env=None, timeout=120):
    """``code`` in a fresh interpreter; returns CompletedProcess. Prints its own peak RSS (kB) last:
    VmHWM, as ru_maxrss keeps the parent's peak across exec."""
    full = dict(os.environ, PYTHONPATH=str(ROOT), **(env or {}))
    script = code + ("\nprint(next(line.split()[1] for line in open('/proc/self/status') "
                     "if line.startswith('VmHWM:')))\n")
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=full, timeout=timeout)


READ_AND_REPORT = """
import sys
from viewer.bake.bakefile import read_bake
from viewer.errors import UserError
try:
    read_bake(sys.argv[1] if len(sys.argv) > 1 else {path!r})
    print("read")
except UserError as exc:
    print("UserError:", exc)
"""


# --- item 8: headers before data --------------------------------------------------------

def test_a_header_declaring_a_huge_shape_is_refused_before_reading(tmp_path):
    meta, arrays = synthetic_bake()
    bad = tmp_path / "huge.npz"
    # 3 TB declared, 16 bytes present: np.load would try to allocate the 3 TB
    write_with(bad, meta, arrays, {"samples": ({"descr": "|u1", "fortran_order": False,
                                                "shape": (4096, 8192, 8192, 3)}, [b"\0" * 16])})
    start = time.perf_counter()
    proc = run_python(READ_AND_REPORT.format(path=str(bad)))
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0, proc.stderr
    assert lines[0].startswith("UserError:") and "declares" in lines[0] and "corrupt" in lines[0], lines
    assert int(lines[-1]) < 400_000  # kB: nothing big was allocated
    assert time.perf_counter() - start < 30
    # through the command line: one line, exit 2
    cli = run_cli("encode", bad, "--out", tmp_path / "x.npz")
    assert cli.returncode == 2 and cli.stderr.count("\n") == 1 and "declares" in cli.stderr, cli.stderr
    assert not (tmp_path / "x.npz").exists()


def test_a_zip_bomb_is_refused_in_bounded_memory_and_time(tmp_path):
    # a bake whose samples are a legitimate shape of 403 MB of zeros, ~0.4 MB compressed
    n, h, w = 2048, 256, 256
    meta, arrays = synthetic_bake(4, h, w)
    arrays["phase"] = sample_phases(n).astype(np.float32)
    arrays["toward_sun"] = toward_sun(sample_phases(n), 30.0).astype(np.float32)
    chunk = bytes(h * w * 3 * 64)
    bomb = tmp_path / "bomb.npz"
    write_with(bomb, meta, arrays, {"samples": ({"descr": "|u1", "fortran_order": False, "shape": (n, h, w, 3)},
                                                (chunk for _ in range(n // 64)))})
    assert bomb.stat().st_size < 4e6
    start = time.perf_counter()
    proc = run_python(READ_AND_REPORT.format(path=str(bomb)), env={"DYNLIGHT_MEMORY_GB": "0.2"})
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("UserError:") and "memory" in lines[0] and "DYNLIGHT_MEMORY_GB" in lines[0], lines
    assert int(lines[-1]) < 250_000  # kB, well below the 403 MB the member expands to
    assert time.perf_counter() - start < 30
    cli = run_cli("encode", bomb, "--out", tmp_path / "x.npz", env={"DYNLIGHT_MEMORY_GB": "0.2"})
    assert cli.returncode == 2 and cli.stderr.count("\n") == 1 and "memory" in cli.stderr, cli.stderr


@pytest.mark.parametrize("key, descr, shape, message", [
    ("samples", "<f8", (4, 8, 8, 3), "'samples' is float64"),  # the format's key, the wrong dtype
    ("mask", "<c8", (8, 8), "no dynlight file holds"),  # a dtype no dynlight file has
    ("position", [("x", "<f4")], (8, 8, 3), "no dynlight file holds"),  # records
    ("normal", "<f4", (8, 8, 4), "'normal' is float32[8, 8, 4]"),
])
def test_a_wrong_dtype_or_shape_is_refused_before_reading(tmp_path, monkeypatch, key, descr, shape, message):
    meta, arrays = synthetic_bake()
    bad = tmp_path / "bad.npz"
    dtype = np.dtype(descr if isinstance(descr, str) else descr)
    header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}
    write_with(bad, meta, arrays, {key: (header, [bytes(int(np.prod(shape)) * dtype.itemsize)])})
    real = np.lib.format.read_array
    read = []

    def spy(fh, *args, **kwargs):
        read.append(fh.name)
        return real(fh, *args, **kwargs)

    monkeypatch.setattr(np.lib.format, "read_array", spy)
    with pytest.raises(UserError, match=message.replace("[", r"\[")):
        read_bake(bad)
    assert set(read) <= {"meta.npy"}  # refused on the headers: no array was read


class _Payload:
    def __reduce__(self):
        return (os.system, (f"touch {MARKER}",))


MARKER = None


def test_an_object_array_is_never_unpickled(tmp_path):
    global MARKER
    MARKER = tmp_path / "pwned"
    meta, arrays = synthetic_bake()
    arrays["samples"] = np.array([_Payload()], dtype=object)
    evil = tmp_path / "evil.npz"
    with zipfile.ZipFile(evil, "w") as zf:
        for key, value in {"meta": np.asarray(json.dumps(meta)), **arrays}.items():
            with zf.open(f"{key}.npy", "w") as fh:
                np.lib.format.write_array(fh, np.asarray(value), allow_pickle=True)
    for read in (read_bake, read_npz, read_coeffs):
        with pytest.raises(UserError, match="object arrays"):
            read(evil)
    cli = run_cli("encode", evil, "--out", tmp_path / "x.npz")
    assert cli.returncode == 2 and cli.stderr.count("\n") == 1 and "object arrays" in cli.stderr
    assert not MARKER.exists()


def test_unknown_members_of_a_bake_are_not_read(tmp_path):
    meta, arrays = synthetic_bake()
    extra = tmp_path / "extra.npz"
    write_with(extra, meta, {**arrays, "notes": np.zeros(3)}, {})
    m, a = read_bake(extra)
    assert "notes" not in a and set(a) == set(arrays)


# --- item 9: bake values ------------------------------------------------------------------

def test_a_synthetic_bake_is_valid(tmp_path):
    meta, arrays = synthetic_bake()
    write_npz(tmp_path / "ok.npz", arrays, meta)
    read_bake(tmp_path / "ok.npz")


def _nan_position(a):
    a["position"][3, 4, 1] = np.nan


def _long_normal(a):
    a["normal"][2, 2] = (0.0, 0.0, 1.1)


def _zero_normal_on_a_covered_texel(a):
    a["normal"][1, 5] = 0.0


def _inf_normal(a):
    a["normal"][0, 0, 0] = np.inf


def _shuffled_phase(a):
    a["phase"][[1, 2]] = a["phase"][[2, 1]]


def _offset_phase(a):
    a["phase"] += np.float32(0.01)


def _short_sun(a):
    a["toward_sun"][1] *= 0.5


def _nan_sky(a):
    a["sky_visibility"][0, 0] = np.nan


@pytest.mark.parametrize("change, message", [
    (_nan_position, "'position' holds non-finite"),
    (_long_normal, "'normal' must hold unit vectors on covered texels"),
    (_zero_normal_on_a_covered_texel, "'normal' must hold unit vectors"),
    (_inf_normal, "'normal' holds non-finite"),
    (_shuffled_phase, r"phase\[1\]"),
    (_offset_phase, r"phase\[0\]"),
    (_short_sun, "'toward_sun' must hold unit vectors"),
    (_nan_sky, "'sky_visibility' holds non-finite"),
])
def test_read_bake_validates_values(tmp_path, change, message):
    meta, arrays = synthetic_bake()
    change(arrays)
    write_npz(tmp_path / "bad.npz", arrays, meta)
    with pytest.raises(UserError, match=message):
        read_bake(tmp_path / "bad.npz")
    cli = run_cli("encode", tmp_path / "bad.npz", "--out", tmp_path / "x.npz")
    assert cli.returncode == 2 and cli.stderr.count("\n") == 1, cli.stderr


def test_zero_normals_are_allowed_where_no_surface_covers_the_texel(tmp_path):
    meta, arrays = synthetic_bake()
    arrays["mask"][:2] = False
    arrays["normal"][:2] = 0.0  # as the bake stores them
    write_npz(tmp_path / "ok.npz", arrays, meta)
    read_bake(tmp_path / "ok.npz")
    arrays["normal"][0, 0] = (0.5, 0.0, 0.0)  # neither zero nor unit
    write_npz(tmp_path / "bad.npz", arrays, meta)
    with pytest.raises(UserError, match="'normal'"):
        read_bake(tmp_path / "bad.npz")


# --- item 10: the umask ---------------------------------------------------------------------

@pytest.mark.parametrize("umask", [0o022, 0o027, 0o077, 0o002])
def test_committed_files_get_0666_minus_the_umask(tmp_path, umask):
    code = (f"import os; os.umask({umask:#o})\n"
            "from viewer.assets import write_npz, atomic_write_bytes\n"
            f"write_npz({str(tmp_path / 'a.npz')!r}, {{}}, {{}})\n"
            f"atomic_write_bytes({str(tmp_path / 'b.bin')!r}, b'x')\n")
    proc = run_python(code)
    assert proc.returncode == 0, proc.stderr
    for name in ("a.npz", "b.bin"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask


def test_commit_temp_never_changes_the_umask(tmp_path, monkeypatch):
    def no_umask(mask):  # another thread creating files meanwhile would get this mask
        raise AssertionError("commit_temp called os.umask")

    monkeypatch.setattr(os, "umask", no_umask)
    write_npz(tmp_path / "c.npz", {"x": np.zeros(2)}, {})
    current = assets.current_umask()
    assert stat.S_IMODE((tmp_path / "c.npz").stat().st_mode) == 0o666 & ~current


# --- item 4: the thesis quantizer's int8 DC term --------------------------------------------

def _decode_at_sample_0(meta, arrays):
    return float(expand(meta, decoded_coeffs(meta, arrays), 0.0).max())


def test_the_thesis_quantizer_refuses_n_where_a_white_texel_would_clip():
    limit = thesis_max_samples(32)
    meta, arrays = synthetic_bake(4096, 1, 1, value=255)
    with pytest.raises(UserError, match=f"supports N <= {limit} samples"):
        encode_bake(meta, arrays, 32, "thesis")
    # at the limit white and black survive (the refused N = 4096 decoded white as 231)
    for value, expected in ((255, 255.0), (0, 0.0)):
        meta, arrays = synthetic_bake(limit, 1, 1, value=value)
        cmeta, carrays = encode_bake(meta, arrays, 32, "thesis")
        assert abs(_decode_at_sample_0(cmeta, carrays) - expected) <= 52 / 2 / np.sqrt(limit) + 1e-3  # Q[0] / 2
        assert cmeta["clipped"] == 0
    # one sample more and the check refuses it (the limit is the largest that works)
    meta, arrays = synthetic_bake(limit + 1, 1, 1, value=255)
    with pytest.raises(UserError, match="thesis quantizer supports"):
        encode_bake(meta, arrays, 32, "thesis")


def test_clipping_is_counted_and_reported_where_it_happens(monkeypatch, capsys):
    from viewer.codec import quantize

    monkeypatch.setattr(quantize, "thesis_max_samples", lambda k: 1 << 20)  # let N = 4096 through
    meta, arrays = synthetic_bake(4096, 1, 2, value=255)
    cmeta, carrays = encode_bake(meta, arrays, 8, "thesis")
    assert cmeta["clipped"] == 6  # the DC term of 2 texels x 3 channels
    assert "clipped 6 of 48 coefficients" in capsys.readouterr().err
    assert _decode_at_sample_0(cmeta, carrays) < 240  # what the refusal prevents
    assert QUANTIZERS["float16"].clipped(np.array([70000.0, 1.0], np.float32)) == 1
    assert QUANTIZERS["affine8"].clipped(np.array([1e9, -1e9], np.float32)) == 0


def test_encode_with_the_thesis_quantizer_at_large_n_is_one_line(tmp_path):
    meta, arrays = synthetic_bake(4096, 2, 2, value=255)
    write_npz(tmp_path / "b.npz", arrays, meta)
    proc = run_cli("encode", tmp_path / "b.npz", "--quant", "thesis", "--coeffs", "32", "--out", tmp_path / "c.npz")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert f"N <= {thesis_max_samples(32)}" in proc.stderr
    assert not (tmp_path / "c.npz").exists()
    ok = run_cli("encode", tmp_path / "b.npz", "--quant", "affine8", "--coeffs", "32", "--quiet",
                 "--out", tmp_path / "c.npz")
    assert ok.returncode == 0, ok.stderr


# --- item 5: the memory budget ----------------------------------------------------------------

@pytest.mark.parametrize("command", [
    ["bake", "--out", "{tmp}/b.npz"],
    ["shot", "--out", "{tmp}/s.png"],
    ["view", "--window", "headless", "--frames", "1"],
])
def test_a_bake_that_cannot_fit_fails_fast_with_one_line(tmp_path, command):
    args = [a.format(tmp=tmp_path) for a in command] + ["--resolution", "8192", "--samples", "4096"]
    start = time.perf_counter()
    proc = run_cli(*args, env={"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "memory" in proc.stderr and "--resolution 8192" in proc.stderr, proc.stderr
    assert time.perf_counter() - start < 20
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "cache") == []


def test_the_budget_follows_dynlight_memory_gb(tmp_path):
    env = {"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache"), "DYNLIGHT_MEMORY_GB": "0.05"}
    proc = run_cli("bake", "--resolution", "64", "--samples", "4", "--out", tmp_path / "b.npz", env=env)
    assert proc.returncode == 2 and "set by DYNLIGHT_MEMORY_GB" in proc.stderr, proc.stderr
    proc = run_cli("bake", "--resolution", "64", "--samples", "4", "--out", tmp_path / "b.npz",
                   env={**env, "DYNLIGHT_MEMORY_GB": "lots"})
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "DYNLIGHT_MEMORY_GB" in proc.stderr
    # encoding: K float32 layers of 4096 x 4096 texels, checked from the bake's headers before reading
    meta, arrays = synthetic_bake(4096, 64, 64)
    write_npz(tmp_path / "big.npz", arrays, meta)
    proc = run_cli("encode", tmp_path / "big.npz", "--coeffs", "4096", "--out", tmp_path / "c.npz",
                   env={"DYNLIGHT_MEMORY_GB": "0.5"})
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--coeffs 4096" in proc.stderr, proc.stderr


def test_a_member_declaring_more_than_deflate_can_expand_is_refused(tmp_path):
    meta, arrays = synthetic_bake()
    path = tmp_path / "liar.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:  # no zip64: 4-byte sizes
        for key, value in {"meta": np.asarray(json.dumps(meta)), **arrays}.items():
            with zf.open(f"{key}.npy", "w") as fh:
                np.lib.format.write_array(fh, np.asarray(value), allow_pickle=False)
    blob = bytearray(path.read_bytes())
    entry = blob.index(b"PK\x01\x02")  # the first central directory entry
    name_len = int.from_bytes(blob[entry + 28:entry + 30], "little")
    assert bytes(blob[entry + 46:entry + 46 + name_len]) == b"meta.npy"
    blob[entry + 24:entry + 28] = (3 << 30).to_bytes(4, "little")  # uncompressed size: 3 GiB
    path.write_bytes(bytes(blob))
    with pytest.raises(UserError, match="more than deflate can expand"):
        read_bake(path)


def test_the_cache_keeps_a_bake_that_does_not_fit_now(tmp_path, monkeypatch):
    from viewer import cache
    from viewer.bake import BakeSettings
    from viewer.budget import MemoryBudgetError
    from viewer.scene import load_scene

    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path))
    scene, settings = load_scene("thesis-room"), BakeSettings(resolution=32, samples=2)
    path, _, _ = cache.load_or_bake(scene, settings, progress=False, log=lambda *a: None)
    monkeypatch.setenv("DYNLIGHT_MEMORY_GB", "1e-6")  # reading it does not fit: an error, not a "corrupt" file
    with pytest.raises(MemoryBudgetError):
        cache.load_or_bake(scene, settings, progress=False, log=lambda *a: None)
    assert path.exists()
