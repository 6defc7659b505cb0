"""The readers' timing metadata on small hand-made files: what is honoured, what is refused."""

from __future__ import annotations

import numpy as np
import pytest

from valveid.errors import InputFileError
from valveid.io.rig.mdf import read_mdf
from valveid.io.rig.tdms import read_tdms

T0 = np.datetime64("2024-05-13T09:30:00", "ns")
WF = {"wf_increment": 1e-4, "wf_start_offset": 0.0}


def _nptdms():
    """npTDMS, or skip the test that needs it."""
    return pytest.importorskip("nptdms")


def tdms(path, objects):
    nptdms = _nptdms()
    with nptdms.TdmsWriter(str(path)) as writer:
        writer.write_segment([nptdms.RootObject({}), *objects])
    return path


def channel(group, name, props, n=50):
    return _nptdms().ChannelObject(group, name, np.arange(n, dtype=np.float64), props)


def stamp(extra_s: float):
    """T0 + ``extra_s`` as a TDMS time stamp (2^-64 s resolution)."""
    seconds = int((T0 - np.datetime64("1904-01-01", "ns")) // np.timedelta64(1, "s"))
    return _nptdms().timestamp.TdmsTimestamp(seconds, int(round(extra_s * 2.0**64)))


def test_tdms_start_times_at_full_resolution(tmp_path):
    """2.5004 ms apart: numpy's microsecond datetimes would lose the 0.4 us."""
    later = stamp(0.0025004)
    path = tdms(
        tmp_path / "a.tdms",
        [
            channel("fast", "A", {**WF, "wf_start_time": stamp(0.0)}),
            channel("slow", "B", {**WF, "wf_start_time": later, "wf_start_offset": 0.001}),
        ],
    )
    rig = read_tdms(path, ["A", "B"])
    assert rig.channels["A"].time_s[0] == 0.0
    assert rig.channels["B"].time_s[0] == pytest.approx(0.0035004, abs=1e-12)
    assert rig.channels["B"].time_s[1] - rig.channels["B"].time_s[0] == pytest.approx(1e-4)
    assert rig.channels["B"].group == "slow"


def test_tdms_waveform_properties_on_the_group(tmp_path):
    path = tdms(
        tmp_path / "g.tdms",
        [
            _nptdms().GroupObject("g", {**WF, "wf_start_time": T0 + np.timedelta64(1, "ms")}),
            channel("g", "A", {}),
            channel("h", "B", {**WF, "wf_start_time": T0}),
        ],
    )
    rig = read_tdms(path, ["A", "B"])
    assert rig.channels["A"].time_s[0] == pytest.approx(1e-3, abs=1e-12)


def test_tdms_start_time_on_some_groups_only_is_refused(tmp_path):
    path = tdms(
        tmp_path / "m.tdms",
        [channel("a", "A", {**WF, "wf_start_time": T0}), channel("b", "B", dict(WF))],
    )
    with pytest.raises(InputFileError, match="cannot be aligned") as info:
        read_tdms(path, ["A", "B"])
    assert "channel 'A' (group 'a')" in str(info.value)
    assert "channel 'B' (group 'b')" in str(info.value)


def test_tdms_frequency_axis_is_refused(tmp_path):
    path = tdms(tmp_path / "f.tdms", [channel("a", "A", {**WF, "wf_xunit_string": "Hz"})])
    with pytest.raises(InputFileError, match="wf_xunit_string = 'Hz'; expected time-sampled"):
        read_tdms(path, ["A"])


def test_tdms_time_channels(tmp_path):
    """Time stamps are absolute; seconds count from the group's wf_start_time."""
    stamps = T0 + np.timedelta64(2, "ms") + (np.arange(50) * 1e5).astype("timedelta64[ns]")
    path = tdms(
        tmp_path / "t.tdms",
        [
            channel("a", "A", {**WF, "wf_start_time": T0}),
            _nptdms().GroupObject("b", {"wf_start_time": T0 + np.timedelta64(1, "ms")}),
            _nptdms().ChannelObject("b", "Time", np.arange(50) * 2e-4, {"unit_string": "s"}),
            channel("b", "B", {}),
            _nptdms().ChannelObject("c", "Time", stamps),
            channel("c", "C", {}),
        ],
    )
    rig = read_tdms(path, ["A", "B", "C"], time_channel="Time")
    np.testing.assert_allclose(rig.channels["B"].time_s, 1e-3 + np.arange(50) * 2e-4, atol=1e-12)
    np.testing.assert_allclose(rig.channels["C"].time_s, 2e-3 + np.arange(50) * 1e-4, atol=1e-12)


def mdf_with_master(path, *, sync_type=None, unit=None):
    pytest.importorskip("asammdf")
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    mdf.append([Signal(np.arange(10.0), np.arange(10) * 2.0, name="A", unit="mm")], comment="g")
    master = mdf.groups[0].channels[mdf.masters_db[0]]
    if sync_type is not None:
        master.sync_type = sync_type
    if unit is not None:
        master.unit = unit
    mdf.save(str(path), overwrite=True)
    mdf.close()
    return path


def test_mdf_master_in_milliseconds_is_converted(tmp_path):
    rig = read_mdf(mdf_with_master(tmp_path / "ms.mf4", unit="ms"), ["A"])
    np.testing.assert_allclose(rig.channels["A"].time_s, np.arange(10) * 2e-3)
    assert rig.channels["A"].group == "g"


@pytest.mark.parametrize(("sync", "what"), [(2, "angle"), (3, "distance")])
def test_mdf_master_not_on_time_is_refused(tmp_path, sync, what):
    path = mdf_with_master(tmp_path / "angle.mf4", sync_type=sync)
    with pytest.raises(InputFileError, match=f"synchronised to {what}, not time"):
        read_mdf(path, ["A"])
