"""Campaign files: exact round trips (CSV, UFF 58, time series) and one error for every problem."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from avis.identification.campaign import Campaign, CampaignError, FrfTest
from avis.identification.campaign_io import (TimeSeries, load_campaign, read_timeseries_csv,
                                             save_campaign)
from avis.physics import reference_table
from avis.spectra import h1_estimate


def _campaign(table=None) -> Campaign:
    rng = np.random.default_rng(42)
    f = np.arange(1, 161) * 0.125 + rng.random(160) * 1e-3  # uneven, full-precision floats
    H = lambda: rng.standard_normal(160) * 1e-4 + 1j * rng.standard_normal(160) * 1e-4  # noqa: E731
    tests = (
        FrfTest("1", {"A1": 1.0}, "M1", "z", "displacement", f, H(), rng.random(160), 19, 1.0,
                {"seeds": {"drive": 12, "ground": 13}, "operator": "ab"}),
        FrfTest("5", {"A1": 1.0, "A2": 1.0, "A3": -1.0, "A4": -1.0}, "M3", "z", "displacement",
                f, H(), rng.random(160), 7, 0.5),
        FrfTest("pos/vec", {"A5": 0.3, "A7": 0.7}, (0.1, -0.02, -0.054), (0.6, 0.0, -0.8),
                "acceleration", f[:40], H()[:40]),
        FrfTest("acc", {"A8": -2.0}, "acc5", None, "velocity", f, H(), None, None, None),
    )
    return Campaign("round trip", "every kind of field", table or reference_table(), tests,
                    None, {"site": "lab 2", "measurement": {"seed": 1, "band": [0.5, 100.0]}})


def _assert_same(a: Campaign, b: Campaign) -> None:
    assert (a.name, a.description, a.table, dict(a.extra)) == (b.name, b.description, b.table,
                                                                dict(b.extra))
    assert len(a.tests) == len(b.tests)
    for s, t in zip(a.tests, b.tests):
        assert (s.id, dict(s.drive), s.point, s.direction, s.quantity, s.averages, s.level,
                dict(s.extra)) == (t.id, dict(t.drive), t.point, t.direction, t.quantity,
                                   t.averages, t.level, dict(t.extra))
        np.testing.assert_array_equal(s.frequency_hz, t.frequency_hz)
        np.testing.assert_array_equal(s.H, t.H)
        if s.coherence is None:
            assert t.coherence is None
        else:
            np.testing.assert_array_equal(s.coherence, t.coherence)


@pytest.mark.parametrize("data_format", ["csv", "uff"])
def test_round_trip_is_exact(tmp_path, data_format):
    original = _campaign()
    path = save_campaign(original, tmp_path / data_format, data_format=data_format)
    assert path.name == "campaign.toml" and "table =" not in path.read_text()
    reread = load_campaign(tmp_path / data_format)
    _assert_same(original, reread)
    assert reread.source == path
    assert all(isinstance(t.point, tuple) for t in reread.tests if not isinstance(t.point, str))


def test_non_reference_table_is_written_and_read(tmp_path):
    table = reference_table().with_parameters(ks=12345.0, L6=0.06)
    path = save_campaign(_campaign(table), tmp_path / "c")
    assert 'table = "table.toml"' in path.read_text()
    assert load_campaign(path).table.parameters()["ks"] == 12345.0


def test_uff_58_mapping(tmp_path):
    import pyuff

    save_campaign(_campaign(), tmp_path, data_format="uff")
    frf, coherence = pyuff.UFF(str(tmp_path / "test_1.uff")).read_sets()
    assert (frf["type"], frf["func_type"], frf["ord_data_type"]) == (58, 4, 6)  # complex double
    assert frf["abscissa_spec_data_type"] == 18 and frf["abscissa_axis_units_lab"] == "Hz"
    assert frf["ordinate_spec_data_type"] == 8 and frf["ordinate_axis_units_lab"] == "m"
    assert frf["orddenom_axis_units_lab"] == "V"
    assert (frf["rsp_node"], frf["rsp_dir"], frf["ref_node"], frf["ref_dir"]) == (1, 3, 201, 3)
    assert frf["load_case_id"] == 0 and "averages=19" in frf["id4"]
    assert coherence["func_type"] == 6
    multi = pyuff.UFF(str(tmp_path / "test_5.uff")).read_sets()[0]
    assert (multi["load_case_id"], multi["rsp_node"], multi["ref_node"]) == (1, 3, 0)
    acc = pyuff.UFF(str(tmp_path / "test_pos_vec.uff")).read_sets()
    assert acc["ordinate_spec_data_type"] == 12 and acc["rsp_dir"] == 0  # one set: no coherence
    # The byte count in the binary header is the true one (pyuff 2.5.8 writes num_pts * 8).
    header = (tmp_path / "test_1.uff").read_bytes().split(b"\n")[1]
    assert int(header[31:43]) == 160 * 3 * 8


def test_uff_quantity_must_agree_with_campaign_toml(tmp_path):
    save_campaign(_campaign(), tmp_path, data_format="uff")
    toml = tmp_path / "campaign.toml"
    toml.write_text(toml.read_text().replace('quantity = "velocity"', 'quantity = "displacement"'))
    with pytest.raises(CampaignError) as info:
        load_campaign(tmp_path)
    (where, message), = info.value.problems
    assert "test_acc.uff" in where and "velocity" in message and "displacement" in message


# --------------------------------------------------------------------------- malformed
GOOD_CSV = "frequency_hz,real,imag\n1.0,1e-4,0\n2.0,2e-4,1e-5\n3.0,1e-4,-1e-5\n"
BAD_CSV = """# comment line 1
frequency_hz,real,imag,coherence
1.0,1e-4,0,0.9
2.0,2e-4,1e-5,0.9
2.0,2e-4,1e-5,0.9
1.5,1e-4,0,0.9
3.0,nan,0,0.9
4.0,1e-4,abc,0.9
5.0,1e-4,0,1.5
"""

def campaign_entry(test_id: str, *more: str, drive: str = "{ A1 = 1.0 }", point: str = '"M1"',
                   direction: str = '"z"', quantity: str = "displacement",
                   data: str | None = "good.csv") -> str:
    """One [[test]] table of a campaign.toml (values as TOML text; ``more``: further
    ``key = value`` lines)."""
    rows = ["[[test]]", f'id = "{test_id}"', f"drive = {drive}",
            f"response = {{ point = {point}, direction = {direction} }}",
            f'quantity = "{quantity}"', *([f'data = "{data}"'] if data else []), *more]
    return "\n".join(rows) + "\n\n"


MALFORMED_HEADER = """
format = "avis-campaign/2"
name = "broken"
description = "every problem at once"
site = "kept"

"""
MALFORMED_TOML = MALFORMED_HEADER + "".join([
    campaign_entry("ok"),
    campaign_entry("ok"),
    campaign_entry("missing-file", data="nowhere.csv"),
    campaign_entry("missing-column", data="no_imag.csv"),
    campaign_entry("bad-lines", data="bad.csv"),
    campaign_entry("bad-fields", "level = -1.0", drive="{ A9 = 1.0 }", point='"M7"',
                   direction='"w"', quantity="force"),
    campaign_entry("zero", drive="{ A1 = 0.0, A2 = 0.0 }", point="[0.1, 0.0, 0.0]",
                   direction="[1.0, 1.0, 0.0]", quantity="velocity"),
    campaign_entry("series", 'timeseries = "series.csv"', drive="{ A1 = 1.0, A2 = -1.0 }",
                   point='"M2"', data=None),
    campaign_entry("both", 'timeseries = "series.csv"', direction='"x"'),
])


def test_malformed_campaign_lists_every_problem(tmp_path):
    (tmp_path / "campaign.toml").write_text(MALFORMED_TOML)
    (tmp_path / "good.csv").write_text(GOOD_CSV)
    (tmp_path / "no_imag.csv").write_text("frequency_hz,real\n1.0,1e-4\n")
    (tmp_path / "bad.csv").write_text(BAD_CSV)
    (tmp_path / "series.csv").write_text("time_s,v_A1,response\n0.0,1.0,0.0\n0.001,0.5,0.1\n")
    with pytest.raises(CampaignError) as info:
        load_campaign(tmp_path)
    problems = info.value.problems
    toml, bad = str(tmp_path / "campaign.toml"), str(tmp_path / "bad.csv")
    expected = [
        (f"{toml}: format", "'avis-campaign/2' is not 'avis-campaign/1'"),
        (f"{toml}: test[1].id", "duplicate test id 'ok'"),
        (f"{toml}: test[2] (id 'missing-file').data", "missing file 'nowhere.csv'"),
        (f"{tmp_path / 'no_imag.csv'} line 1", "missing column 'imag'"),
        (f"{bad} line 5", "frequency 2 Hz duplicate"),
        (f"{bad} line 6", "frequency 1.5 Hz not increasing"),
        (f"{bad} line 7", "real is nan (NaN or infinite)"),
        (f"{bad} line 8", "imag = 'abc' is not a number"),
        (f"{bad} line 9", "coherence 1.5 is outside [0, 1]"),
        (f"{toml}: test[5] (id 'bad-fields').drive.A9", "unknown actuator 'A9'"),
        (f"{toml}: test[5] (id 'bad-fields').response.point", "unknown point 'M7'"),
        (f"{toml}: test[5] (id 'bad-fields').response.direction", "'w' is not x, y or z"),
        (f"{toml}: test[5] (id 'bad-fields').quantity", "'force' is not one of"),
        (f"{toml}: test[5] (id 'bad-fields').level", "must be a finite number positive"),
        (f"{toml}: test[6] (id 'zero').drive", "weights are all zero"),
        (f"{toml}: test[6] (id 'zero').response.direction", "is not a unit vector"),
        (f"{tmp_path / 'series.csv'} line 1", "missing column 'v_A2'"),
        (f"{toml}: test[8] (id 'both')", "needs exactly one of data"),
    ]
    for where, message in expected:
        assert any(w == where and message in m for w, m in problems), \
            f"not reported: {where}: {message}\n{info.value}"
    assert len(problems) == len(expected), str(info.value)
    assert str(info.value).startswith(f"{toml}: {len(expected)} problem(s)")


def test_unknown_fields_are_kept_and_ignored(tmp_path):
    text = MALFORMED_HEADER.replace("avis-campaign/2", "avis-campaign/1")
    text += campaign_entry("1", "temperature_c = 21.5",
                           'sensor = { model = "B&K 4381", serial = 123 }')
    (tmp_path / "campaign.toml").write_text(text)
    (tmp_path / "good.csv").write_text(GOOD_CSV)
    campaign = load_campaign(tmp_path / "campaign.toml")
    assert campaign.extra == {"site": "kept"}
    test = campaign.test("1")
    assert test.extra == {"temperature_c": 21.5, "sensor": {"model": "B&K 4381", "serial": 123}}
    assert test.coherence is None and test.averages is None and test.level is None
    np.testing.assert_array_equal(test.H, [1e-4, 2e-4 + 1e-5j, 1e-4 - 1e-5j])


def test_missing_and_unparsable_campaign_toml(tmp_path):
    with pytest.raises(CampaignError, match="missing file"):
        load_campaign(tmp_path)
    (tmp_path / "campaign.toml").write_text('format = "avis-campaign/1"\nname = \n')
    with pytest.raises(CampaignError, match=r"not valid TOML.*line 2"):
        load_campaign(tmp_path)


def test_line_problems_are_capped_per_file(tmp_path):
    rows = "\n".join(f"{k},nan,0" for k in range(1, 51))
    (tmp_path / "nan.csv").write_text("frequency_hz,real,imag\n" + rows + "\n")
    (tmp_path / "campaign.toml").write_text('format = "avis-campaign/1"\nname = "n"\n'
                                            + campaign_entry("1", data="nan.csv"))
    with pytest.raises(CampaignError) as info:
        load_campaign(tmp_path)
    assert len(info.value.problems) == 21
    assert info.value.problems[-1][1] == "30 more line problem(s) not listed"


# --------------------------------------------------------------------------- time series
def _series(drive, n=20000, h=1e-3, seed=3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random drive and a resonant response (2nd-order, 8 Hz, 5 % damping, discretised)."""
    from scipy import signal

    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    b, a = signal.cont2discrete(([1.0], [1.0, 2 * 0.05 * 50.0, 50.0 ** 2]), h, method="zoh")[:2]
    y = signal.lfilter(np.ravel(b), a, u) * 1e3 + 1e-3 * rng.standard_normal(n)
    return np.arange(n) * h, u, y


def test_time_series_campaign_gives_the_direct_h1(tmp_path):
    drive = {"A1": 1.0, "A2": 1.0, "A3": -1.0, "A4": -1.0}
    t, u, y = _series(drive)
    series = TimeSeries(t, {a: w * u for a, w in drive.items()}, y, "acceleration",
                        segment_s=2.0, overlap=0.5, band_hz=(1.0, 50.0))
    placeholder = FrfTest("5", drive, "M3", "z", "displacement", np.array([1.0]), np.array([0j]))
    campaign = Campaign("ts", "", reference_table(), (placeholder,))
    path = save_campaign(campaign, tmp_path, timeseries={"5": series})
    assert 'timeseries = "test_5_timeseries.csv"' in path.read_text()
    test = load_campaign(tmp_path).test("5")

    direct = h1_estimate(u, y, 1000.0, segment_s=2.0, overlap=0.5)
    keep = (direct.frequency_hz >= 1.0) & (direct.frequency_hz <= 50.0)
    w = 2 * np.pi * direct.frequency_hz[keep]
    np.testing.assert_array_equal(test.frequency_hz, direct.frequency_hz[keep])
    np.testing.assert_allclose(test.H, direct.H[keep] / -w ** 2, rtol=1e-13)
    np.testing.assert_allclose(test.coherence, direct.coherence[keep], rtol=1e-12)
    assert test.averages == direct.averages == 19 and test.quantity == "displacement"


def test_time_series_problems(tmp_path):
    drive = {"A1": 1.0, "A3": -1.0}
    lines = ["time_s,v_A1,v_A3,response"]
    lines += [f"{k * 1e-3!r},{math.sin(k)!r},{math.sin(k)!r},0.0" for k in range(100)]  # A3 sign wrong
    path = tmp_path / "s.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(CampaignError, match="not one signal times the drive"):
        read_timeseries_csv(path, drive, segment_s=0.05)
    lines[50] = "0.0495,0.1,-0.1,0.0"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(CampaignError) as info:
        read_timeseries_csv(path, drive, segment_s=0.05)
    assert any(w.endswith("line 51") and "off the uniform grid" in m for w, m in info.value.problems)


def test_save_rejects_what_it_cannot_write(tmp_path):
    campaign = _campaign()
    with pytest.raises(ValueError, match="data_format"):
        save_campaign(campaign, tmp_path, data_format="mat")
    with pytest.raises(ValueError, match="unknown test id"):
        t, u, y = _series({"A1": 1.0}, n=100)
        save_campaign(campaign, tmp_path, timeseries={"nope": TimeSeries(t, {"A1": u}, y)})
    clash = FrfTest("x", {"A1": 1.0}, "M1", "z", "displacement", np.array([1.0]), np.array([0j]),
                    extra={"data": "other.csv"})
    with pytest.raises(ValueError, match="format fields"):
        save_campaign(Campaign("c", "", reference_table(), (clash,)), tmp_path)


def test_file_names_are_safe_and_unique(tmp_path):
    f, H = np.array([1.0, 2.0]), np.array([1j, 2j])
    tests = tuple(FrfTest(i, {"A1": 1.0}, "M1", "z", "displacement", f, H) for i in ("a/b", "a_b", "A_B"))
    save_campaign(Campaign("c", "", reference_table(), tests), tmp_path)
    names = sorted(p.name for p in Path(tmp_path).glob("test_*.csv"))
    assert names == ["test_A_B_3.csv", "test_a_b.csv", "test_a_b_2.csv"]
    assert [t.id for t in load_campaign(tmp_path).tests] == ["a/b", "a_b", "A_B"]
