"""GPX, NMEA 0183 and CSV readers on hand-made files, good and bad."""

from __future__ import annotations

from datetime import UTC, datetime
from functools import reduce
from pathlib import Path

import numpy as np
import pytest

from edge_agent.errors import SourceError
from edge_agent.sources.gnss import detect_format, read_gnss

T0 = datetime(2026, 12, 14, 10, 0, 0, tzinfo=UTC).timestamp()

GPX = """<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">
  <trk><trkseg>
    <trkpt lat="42.6438" lon="-83.1865"><ele>280.5</ele><time>2026-12-14T10:00:00Z</time>
      <fix>3d</fix><hdop>0.9</hdop></trkpt>
    <trkpt lat="42.64385" lon="-83.1864"><ele>280.6</ele><time>2026-12-14T10:00:00.5Z</time>
      <extensions><speed>12.5</speed></extensions></trkpt>
  </trkseg><trkseg>
    <trkpt lat="42.6439" lon="-83.1863"><time>2026-12-14T11:00:01+01:00</time></trkpt>
  </trkseg></trk>
</gpx>
"""


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_gpx_points_in_time_order(tmp_path: Path) -> None:
    tr = read_gnss(_write(tmp_path, "a.gpx", GPX))
    assert len(tr) == 3
    np.testing.assert_allclose(tr.t, [T0, T0 + 0.5, T0 + 1.0])
    np.testing.assert_allclose(tr.lat, [42.6438, 42.64385, 42.6439])
    assert tr.alt[0] == 280.5 and np.isnan(tr.alt[2])
    assert tr.fix.tolist() == [3, -1, -1]
    assert tr.dop[0] == 0.9 and tr.speed[1] == 12.5


def test_gpx_errors_name_the_line(tmp_path: Path) -> None:
    no_time = GPX.replace("<time>2026-12-14T10:00:00.5Z</time>", "")
    with pytest.raises(SourceError, match=r"b\.gpx: line 6: trkpt has no <time>"):
        read_gnss(_write(tmp_path, "b.gpx", no_time))
    bad_lat = GPX.replace('lat="42.6439"', 'lat="north"')
    with pytest.raises(SourceError, match=r"line 9: trkpt lat/lon 'north'"):
        read_gnss(_write(tmp_path, "c.gpx", bad_lat))
    truncated = GPX[: GPX.index("</trkseg><trkseg>")]
    with pytest.raises(SourceError, match=r"d\.gpx: line \d+, column \d+: no element found"):
        read_gnss(_write(tmp_path, "d.gpx", truncated))
    with pytest.raises(SourceError, match="not <gpx>"):
        read_gnss(_write(tmp_path, "e.gpx", "<kml></kml>"))


def test_gpx_entities_refused(tmp_path: Path) -> None:
    bomb = '<?xml version="1.0"?><!DOCTYPE gpx [<!ENTITY a "aaaa"><!ENTITY b "&a;&a;">]><gpx>&b;</gpx>'
    with pytest.raises(SourceError, match="refused"):
        read_gnss(_write(tmp_path, "bomb.gpx", bomb))


def _nmea(body: str) -> str:
    return f"${body}*{reduce(lambda a, c: a ^ ord(c), body, 0):02X}"


def _rmc(talker: str, hhmmss: str, date: str = "141226") -> str:
    return _nmea(f"{talker}RMC,{hhmmss},A,4238.6280,N,08311.1900,W,19.44,45.0,{date},,,A")


def _gga(talker: str, hhmmss: str) -> str:
    return _nmea(f"{talker}GGA,{hhmmss},4238.6280,N,08311.1900,W,1,09,0.8,280.5,M,-34.0,M,,")


def test_nmea_merges_rmc_and_gga_across_talkers(tmp_path: Path) -> None:
    lines = [
        _rmc("GP", "100000.00"), _gga("GP", "100000.00"), _nmea("GPGSV,3,1,11,01,02,03,04"),
        _rmc("GN", "100000.50"), _gga("GN", "100000.50"), _gga("GL", "100001.00"),
        _nmea("GPRMC,100001.50,V,,,,,,,141226,,,N"),
    ]  # fmt: skip
    tr = read_gnss(_write(tmp_path, "log.nmea", "\r\n".join(lines) + "\r\n"))
    assert detect_format(tmp_path / "log.nmea") == "nmea"
    np.testing.assert_allclose(tr.t, [T0, T0 + 0.5, T0 + 1.0])
    np.testing.assert_allclose(tr.lat, 42 + 38.628 / 60)
    np.testing.assert_allclose(tr.lon, -(83 + 11.19 / 60))
    np.testing.assert_allclose(tr.alt, 280.5)
    np.testing.assert_allclose(tr.dop, 0.8)
    assert tr.speed[0] == pytest.approx(10.0, abs=0.01)  # 19.44 kn
    assert np.isnan(tr.speed[2])  # GGA only: no speed, date from the RMC before it


def test_nmea_midnight_rollover(tmp_path: Path) -> None:
    lines = [_rmc("GP", "235959.50", "131226"), _gga("GP", "000000.00")]
    tr = read_gnss(_write(tmp_path, "m.nmea", "\n".join(lines)))
    np.testing.assert_allclose(np.diff(tr.t), [0.5])


def test_nmea_errors_name_the_line(tmp_path: Path) -> None:
    good = [_rmc("GP", "100000.00"), _gga("GP", "100000.00")]
    bad_sum = [*good, _rmc("GP", "100001.00")[:-2] + "00"]
    with pytest.raises(SourceError, match=r"a\.nmea: line 3: checksum mismatch"):
        read_gnss(_write(tmp_path, "a.nmea", "\n".join(bad_sum)))
    truncated = [*good, _rmc("GP", "100001.00")[:30]]
    with pytest.raises(SourceError, match=r"line 3: RMC sentence without a checksum \(truncated\?\)"):
        read_gnss(_write(tmp_path, "b.nmea", "\n".join(truncated)))
    garbage = [*good, "hello"]
    with pytest.raises(SourceError, match="line 3: not an NMEA sentence"):
        read_gnss(_write(tmp_path, "c.nmea", "\n".join(garbage)))
    with pytest.raises(SourceError, match="no valid RMC"):
        read_gnss(_write(tmp_path, "d.nmea", _gga("GP", "100000.00")))
    bad_field = [*good, _nmea("GPRMC,100001.00,A,4238.6280,Q,08311.1900,W,1,1,141226,,,A")]
    with pytest.raises(SourceError, match="line 3: bad RMC sentence: hemisphere 'Q'"):
        read_gnss(_write(tmp_path, "e.nmea", "\n".join(bad_field)))
    for date in ("999999", "300226", "001226"):  # valid checksums, but no such day
        bad_date = [*good, _rmc("GP", "100001.00", date)]
        with pytest.raises(SourceError, match=f"f\\.nmea: line 3: bad RMC sentence: date '{date}' is not a valid"):
            read_gnss(_write(tmp_path, "f.nmea", "\n".join(bad_date)))


CSV = "t,lat,lon,alt,speed\n" + "\n".join(
    f"{T0 + i / 18:.6f},{42.6438 + i * 1e-5:.7f},-83.1865,280.0,25" for i in range(5)
)


def test_csv(tmp_path: Path) -> None:
    tr = read_gnss(_write(tmp_path, "gps.csv", CSV + "\n"))
    assert len(tr) == 5 and tr.speed[0] == 25 and np.all(tr.fix == -1)
    np.testing.assert_allclose(np.diff(tr.t), 1 / 18, atol=1e-6)
    assert detect_format(tmp_path / "gps.csv") == "csv"


def test_csv_errors_name_the_line(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match=r"line 1: header lacks alt"):
        read_gnss(_write(tmp_path, "a.csv", "t,lat,lon\n1,2,3\n"))
    with pytest.raises(SourceError, match=r"line 4: column 'lat' is 'x', not a number"):
        read_gnss(_write(tmp_path, "b.csv", CSV.replace("42.6438200", "x")))
    lines = CSV.splitlines()
    cut = "\n".join([*lines[:-1], lines[-1][:12]])
    with pytest.raises(SourceError, match=r"line 6: fewer fields than the header \(truncated\?\)"):
        read_gnss(_write(tmp_path, "c.csv", cut))
    with pytest.raises(SourceError, match=r"line 2: lat/lon 95\.0"):
        read_gnss(_write(tmp_path, "d.csv", "t,lat,lon,alt\n1797242400,95,1,0\n"))


def test_unknown_and_empty_files(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="empty"):
        read_gnss(_write(tmp_path, "x.gpx", ""))
    with pytest.raises(SourceError, match="not a GNSS format"):
        read_gnss(_write(tmp_path, "x.bin", "PK\x03\x04zip"))
    with pytest.raises(SourceError, match="No such file"):
        read_gnss(tmp_path / "missing.csv")
