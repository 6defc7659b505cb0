"""``valveid import`` on a simulated MDF4 rig file, and its one-line errors."""

from __future__ import annotations

from valveid.cli import main
from valveid.io.records import read_record


def test_import_writes_one_record_per_speed_step(mdf_file, mdf_map, tmp_path, capsys):
    out = tmp_path / "records"
    assert main(["import", str(mdf_file), "--map", str(mdf_map), "-o", str(out)]) == 0
    written = sorted(out.glob("*.csv"))
    assert len(written) == 3
    speeds = sorted(read_record(p).cam_rpm for p in written)
    for got, want in zip(speeds, (1000.0, 2000.0, 3000.0), strict=True):
        assert abs(got - want) / want < 1e-3
    assert "3 records" in capsys.readouterr().out


def test_import_errors_are_one_line(mdf_file, tmp_path, capsys):
    bad_map = tmp_path / "map.toml"
    bad_map.write_text(
        '[channels.valve_lift_mm]\nname = "NOPE"\nunit = "mm"\n'
        '[angle]\nkind = "trigger"\nchannel = "ENC_Z"\nencoder_on = "camshaft"\n'
        "angle_at_index_deg = 0.0\n"
    )
    assert main(["import", str(mdf_file), "--map", str(bad_map), "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("valveid: error:") and "NOPE" in err[0]
