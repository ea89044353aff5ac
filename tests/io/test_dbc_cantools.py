"""Acceptance: the vectorised decode plan equals cantools' per-frame decoding (decode_choices=False, scaling=True)."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcal.toolkit.io.dbc import compile_plan, decode_rows, load_plan

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "can"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} not available")
    return path


def compare_with_cantools(db, payloads: list[bytes], message_name: str, width: int | None = None) -> int:
    """Decode `payloads` with the plan and with cantools; assert identical. Returns frames cantools decoded."""
    plan = compile_plan(db)
    m = plan.message(message_name)
    cmsg = db.get_message_by_name(message_name)
    width = width or max(max((len(p) for p in payloads), default=8), m.length)
    data = np.zeros((len(payloads), width), np.uint8)
    for i, p in enumerate(payloads):
        data[i, : len(p)] = np.frombuffer(p, np.uint8)
    lengths = np.array([len(p) for p in payloads])
    res = decode_rows(m, data, lengths, j1939_na=False)
    n_ok = 0
    for i, p in enumerate(payloads):
        try:
            ref = cmsg.decode(p, decode_choices=False, scaling=True)
        except cantools.database.DecodeError:
            assert not res.ok[i], f"{message_name} frame {i}: cantools fails, plan decoded {p.hex()}"
            continue
        assert res.ok[i], f"{message_name} frame {i}: plan failed on {p.hex()}"
        n_ok += 1
        for s in m.signals:
            got = res.values[s.name][i]
            if s.name in ref:
                want = float(ref[s.name])
                assert got == want or (np.isnan(got) and np.isnan(want)), (
                    f"{message_name}.{s.name} frame {i} {p.hex()}: plan {got!r} cantools {want!r}")
            else:
                assert np.isnan(got), f"{message_name}.{s.name} frame {i}: plan {got} but cantools has no value"
    return n_ok


def _random_payloads(rng: np.random.Generator, length: int, n: int, short: bool = True) -> list[bytes]:
    out = [bytes(rng.integers(0, 256, length, dtype=np.uint8)) for _ in range(n)]
    out += [b"\xff" * length, b"\x00" * length]
    if short and length > 1:
        out += [bytes(rng.integers(0, 256, length - 1, dtype=np.uint8)), bytes(length + 3)]
    return out


def _encoded_payloads(rng: np.random.Generator, cmsg, n: int) -> list[bytes]:
    """Frames encoded by cantools from random raw values (all multiplexer branches)."""
    out = []
    for _ in range(n):
        raw = {}
        for s in cmsg.signals:
            if s.conversion.is_float:
                raw[s.name] = float(rng.normal(0, 1e3))
            elif s.is_signed:
                raw[s.name] = int(rng.integers(-(1 << (s.length - 1)), 1 << (s.length - 1), dtype=np.int64))
            else:
                raw[s.name] = int(rng.integers(0, 1 << min(s.length, 63), dtype=np.uint64))
        try:
            out.append(bytes(cmsg.encode(raw, scaling=False, strict=False)))
        except Exception:  # encoding picks a mux branch; signals of other branches are fine to fail
            continue
    return out


@pytest.mark.parametrize("name", ["multiplex.dbc", "multiplex_2.dbc", "issue_184_extended_mux_multiple_values.dbc",
                                  "motohawk.dbc", "signed.dbc", "floating_point.dbc", "choices.dbc", "abs.dbc",
                                  "vehicle.dbc", "j1939.dbc", "variable_dlc.dbc"])
def test_cantools_dbcs_random_and_encoded_frames(name: str) -> None:
    path = _need(REAL / "cantools" / name)
    db = cantools.database.load_file(str(path), strict=False)
    rng = np.random.default_rng(len(name))
    total = 0
    for cmsg in db.messages:
        if cmsg.is_container:
            continue
        payloads = _random_payloads(rng, cmsg.length, 40) + _encoded_payloads(rng, cmsg, 20)
        total += compare_with_cantools(db, payloads, cmsg.name)
    assert total > 0


def test_extended_multiplexing_selects_like_cantools() -> None:
    path = _need(REAL / "cantools" / "issue_184_extended_mux_multiple_values.dbc")
    db = cantools.database.load_file(str(path))
    plan = compile_plan(db)
    m = plan.message("ext_MUX_multiple_values")
    data = np.array([[mux, 0x85, 0, 0, 0, 0, 0, 0] for mux in range(7)], np.uint8)
    res = decode_rows(m, data, np.full(7, 8))
    # SG_MUL_VAL_ muxed_0_3_4_5 MUX 0-0, 3-5: present for 0, 3, 4, 5 only; mux 6 selects nothing → error
    np.testing.assert_array_equal(~np.isnan(res.values["muxed_0_3_4_5"]), [1, 0, 0, 1, 1, 1, 0])
    np.testing.assert_array_equal(res.ok, [1, 1, 1, 1, 1, 1, 0])
    assert res.values["muxed_1"][1] == 0x85 - 256  # signed 8 bit


def _read_mf4(path: Path):
    try:
        from tcal.toolkit.io.readers import read_log
    except ImportError:  # pragma: no cover - readers not yet merged
        pytest.skip("tcal.toolkit.io.readers not available")
    return read_log(path)


def test_real_canedge_mf4_with_css_j1939_dbc_equals_cantools() -> None:
    mf4 = _need(REAL / "css-electronics" / "FCBF0606_00003482_00000001-60B621D9.MF4")
    dbc = _need(REAL / "css-electronics" / "CSS-Electronics-SAE-J1939-DEMO.dbc")
    frames = _read_mf4(mf4)
    db = cantools.database.load_file(str(dbc))
    plan = load_plan(dbc)
    assert plan.j1939
    from tcal.toolkit.io.j1939 import pgn_array

    pgns = pgn_array(frames.arbitration_id)
    checked = 0
    for m in plan.messages:
        rows = np.flatnonzero(frames.is_extended & (pgns == m.pgn))
        assert rows.size > 100, m.name  # EEC1 and CCVS1 are both in this log, from SA 0x00 (DBC says 0xFE)
        payloads = [bytes(frames.data[r, : frames.dlc[r]]) for r in rows]
        checked += compare_with_cantools(db, payloads, m.name)
        res = decode_rows(m, frames.data[rows], frames.dlc[rows], j1939_na=False)
        assert res.ok.all()
    assert checked == 577 + 184


def test_generic_path_for_long_payloads_matches_fast_path() -> None:
    """Signals of a 64-byte message go through the per-byte path; compare with cantools there too."""
    sigs = ['SG_ A : 3|13@1+ (0.5,1) [0|0] "" X', 'SG_ B : 500|12@1- (1,0) [0|0] "" X',
            'SG_ C : 263|20@0- (0.25,-3) [0|0] "" X', 'SG_ D : 64|64@1+ (1,0) [0|0] "" X']
    db = cantools.database.load_string(_dbc_text(64, sigs), database_format="dbc", strict=False)
    rng = np.random.default_rng(3)
    assert compare_with_cantools(db, _random_payloads(rng, 64, 200, short=False), "M") == 202


def _dbc_text(length: int, sig_lines: list[str], valtypes: str = "") -> str:
    body = "\n ".join(sig_lines)
    return (f'VERSION ""\nNS_ :\nBS_:\nBU_: X\nBO_ 100 M: {length} X\n {body}\n\n{valtypes}\n')


@st.composite
def layouts(draw):
    length = draw(st.sampled_from([8, 8, 8, 16, 64]))
    is_float = draw(st.booleans()) if length >= 8 else False
    little = draw(st.booleans())
    if is_float:
        n_bits = draw(st.sampled_from([32, 64]))
    else:
        n_bits = draw(st.integers(1, 64))
    seq = draw(st.integers(0, 8 * length - n_bits))
    start = seq if little else 8 * (seq // 8) + 7 - seq % 8
    signed = draw(st.booleans()) and not is_float
    scale = draw(st.sampled_from([1, 2, 0.1, 0.125, 0.001, 1e-6, 0.00390625, 3.7, -0.5, 1000]))
    offset = draw(st.sampled_from([0, 1, -125, -40, 0.5, 1e3, -3.25e-3]))
    return length, start, n_bits, little, signed, is_float, scale, offset


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(layout=layouts(), seed=st.integers(0, 2**32 - 1))
def test_random_signal_layouts_equal_cantools(layout, seed: int) -> None:
    length, start, n_bits, little, signed, is_float, scale, offset = layout
    line = (f'SG_ S : {start}|{n_bits}@{1 if little else 0}{"-" if signed else "+"} ({scale!r},{offset!r}) '
            f'[0|0] "u" X')
    val = f"SIG_VALTYPE_ 100 S : {1 if n_bits == 32 else 2};" if is_float else ""
    db = cantools.database.load_string(_dbc_text(length, [line], val), database_format="dbc", strict=False)
    cmsg = db.get_message_by_name("M")
    assert cmsg.get_signal_by_name("S").conversion.is_float == is_float
    rng = np.random.default_rng(seed)
    payloads = _random_payloads(rng, length, 20) + _encoded_payloads(rng, cmsg, 20)
    assert compare_with_cantools(db, payloads, "M") >= 20
