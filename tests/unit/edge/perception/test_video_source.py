"""The video reader: frames in order, corrupt frames skipped and counted, bad files refused."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from edge_agent.errors import SourceError
from edge_agent.geo.camera import CameraModel
from edge_agent.sources.video import VideoSource

SIZE = (160, 120)


def _write(path: Path, fourcc: str, n: int = 20) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*fourcc), 30.0, SIZE)
    assert writer.isOpened()
    for i in range(n):
        writer.write(np.full((SIZE[1], SIZE[0], 3), 10 * i, np.uint8))
    writer.release()
    return path


def _jpeg_starts(data: bytes) -> list[int]:
    return [i for i in range(len(data) - 2) if data[i] == 0xFF and data[i + 1] == 0xD8 and data[i + 2] == 0xFF]


def test_reads_every_frame_with_its_time(tmp_path: Path):
    source = VideoSource(_write(tmp_path / "v.mp4", "mp4v"))
    frames = list(source.frames())
    assert [i for i, _, _ in frames] == list(range(20))
    assert frames[3][1] == pytest.approx(0.1)
    assert source.skipped == 0 and source.frames_read == 20 and source.frame_count == 20
    assert frames[5][2].shape == (120, 160, 3) and abs(int(frames[5][2].mean()) - 50) <= 6


def test_a_corrupt_frame_is_skipped_and_counted(tmp_path: Path):
    path = _write(tmp_path / "m.avi", "MJPG")
    data = bytearray(path.read_bytes())
    k = _jpeg_starts(bytes(data))[10]
    data[k + 150 : k + 250] = bytes(100)  # destroy part of frame 10's entropy-coded data (frames are ~330 B)
    path.write_bytes(bytes(data))
    source = VideoSource(path)
    indices = [i for i, _ in source]
    assert source.skipped == 1 and 10 not in indices
    assert indices == [i for i in range(20) if i != 10]  # later frames keep their own index and time


def test_processing_counts_the_frames_it_could_not_decode(tmp_path: Path):
    """The count reaches `process` (its summary line) through the perception source."""
    from edge_agent.sources.perceived_video import VideoPerception

    path = _write(tmp_path / "m.avi", "MJPG")
    data = bytearray(path.read_bytes())
    for k in _jpeg_starts(bytes(data))[8:10]:
        data[k + 150 : k + 250] = bytes(100)
    path.write_bytes(bytes(data))
    cam = CameraModel(160, 120, 100.0, 100.0, 80.0, 60.0, 1.35, 2.0)
    source = VideoPerception(path, cam)
    seen = [fp.frame_index for fp in source.frames(0, 20)]
    assert source.frames_skipped == 2 and 8 not in seen and 9 not in seen and seen[-1] == 19


def test_truncated_files_are_errors_naming_the_file(tmp_path: Path):
    mp4 = _write(tmp_path / "t.mp4", "mp4v")
    mp4.write_bytes(mp4.read_bytes()[: mp4.stat().st_size // 2])
    with pytest.raises(SourceError, match=r"t\.mp4: cannot be opened"):
        VideoSource(mp4)
    avi = _write(tmp_path / "t.avi", "MJPG")
    avi.write_bytes(avi.read_bytes()[: avi.stat().st_size // 2])
    source = VideoSource(avi)
    got: list[int] = []
    with pytest.raises(SourceError, match=r"t\.avi is truncated or damaged: decoding stopped after frame \d+ of 20"):
        got.extend(i for i, _ in source)
    assert 1 <= len(got) < 20  # the good frames came first


def test_unreadable_and_missing_files(tmp_path: Path):
    with pytest.raises(SourceError, match="no such file"):
        VideoSource(tmp_path / "none.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00" * 1000)
    with pytest.raises(SourceError, match=r"junk\.mp4"):
        VideoSource(junk)


def test_frames_of_the_wrong_size_for_the_camera(tmp_path: Path):
    cam = CameraModel(1920, 1440, 1100.0, 1100.0, 960.0, 720.0, 1.35, 2.0)
    with pytest.raises(SourceError, match="is 160x120 px but the camera file describes 1920x1440 px"):
        VideoSource(_write(tmp_path / "v.mp4", "mp4v", 3), cam)
    ok = CameraModel(160, 120, 100.0, 100.0, 80.0, 60.0, 1.35, 2.0)
    assert len(list(VideoSource(tmp_path / "v.mp4", ok))) == 3


def test_a_camera_that_sees_no_road_names_its_file(tmp_path: Path):
    """pitch_deg -40 passes the camera checks but looks at the sky: an error, not a run that finds nothing."""
    from edge_agent.errors import ConfigError
    from edge_agent.sources.perceived_video import VideoPerception

    sky = CameraModel(160, 120, 100.0, 100.0, 80.0, 60.0, 1.35, -40.0)
    source = VideoPerception(_write(tmp_path / "v.mp4", "mp4v", 3), sky, "camera file cam.json")
    with pytest.raises(ConfigError, match=r"camera file cam\.json: the camera sees no usable road area"):
        list(source.frames(0, 3))


def test_a_range_of_frames(tmp_path: Path):
    source = VideoSource(_write(tmp_path / "v.mp4", "mp4v"))
    got = list(source.frames(5, 9))
    assert [i for i, _, _ in got] == [5, 6, 7, 8]
    assert got[0][1] == pytest.approx(5 / 30)
    full = dict(source)
    np.testing.assert_array_equal(got[2][2], full[7])


def _textured(path: Path, fourcc: str, n: int = 6) -> Path:
    """Frames with every grey level and colour, so that the luma plane's levels can be told."""
    rng = np.random.default_rng(3)
    base = cv2.normalize(
        cv2.GaussianBlur(rng.integers(0, 256, (SIZE[1], SIZE[0], 3), np.uint8), (9, 9), 0),
        None,
        0,
        255,
        cv2.NORM_MINMAX,
    )
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*fourcc), 30.0, SIZE)
    assert writer.isOpened()
    for i in range(n):
        writer.write(np.roll(base, 4 * i, axis=1))
    writer.release()
    return path


@pytest.mark.parametrize(("fourcc", "name", "levels"), [("mp4v", "y.mp4", (16, 235)), ("MJPG", "y.avi", (0, 255))])
def test_luma_frames_are_the_decoders_own_plane_with_its_levels(tmp_path: Path, fourcc: str, name: str, levels):
    source = VideoSource(_textured(tmp_path / name, fourcc))
    assert source.luma_levels == levels  # studio-range MPEG-4, full-range motion JPEG
    bgr = [img for _, _, img in source.frames()]
    luma = [img for _, _, img in source.frames(luma=True)]
    assert len(luma) == len(bgr) == 6 and luma[0].shape == (SIZE[1], SIZE[0]) and luma[0].dtype == np.uint8
    black, white = levels
    for y, frame in zip(luma, bgr, strict=True):
        stretched = (y.astype(float) - black) * 255.0 / (white - black)
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(float)
        assert np.abs(stretched - grey).mean() < 2.0  # the same brightness, to the decoder's rounding
        assert np.corrcoef(stretched.ravel(), grey.ravel())[0, 1] > 0.99


def test_a_plane_that_is_not_luma_is_converted_from_bgr(tmp_path: Path):
    # PNG-coded video decodes to packed RGB: OpenCV would hand over interleaved bytes as "the plane".
    path = _textured(tmp_path / "rgb.avi", "png ")
    source = VideoSource(path)
    assert source.luma_levels == (0, 255)
    luma = [img for _, _, img in source.frames(luma=True)]
    bgr = [img for _, _, img in source.frames()]
    assert all(np.array_equal(y, cv2.cvtColor(b, cv2.COLOR_BGR2GRAY)) for y, b in zip(luma, bgr, strict=True))


def test_reading_the_luma_plane_prints_no_opencv_warning(tmp_path: Path, capfd: pytest.CaptureFixture[str]):
    # OpenCV warns that it hands a YUV plane over unconverted; asked for, it is not news to the user.
    source = VideoSource(_textured(tmp_path / "q.mp4", "mp4v"))
    assert len(list(source.frames(luma=True))) == 6 and source.luma_levels == (16, 235)
    assert "unsupported picture format" not in capfd.readouterr().err


def test_a_truncated_video_gives_one_line_on_stderr(tmp_path: Path):
    """FFmpeg's own complaint ("moov atom not found") would come before the command's error."""
    import json
    import subprocess
    import sys

    mp4 = _write(tmp_path / "t.mp4", "mp4v")
    mp4.write_bytes(mp4.read_bytes()[: mp4.stat().st_size // 2])
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps(CameraModel(160, 120, 100.0, 100.0, 80.0, 60.0, 1.35, 2.0).to_dict()))
    args = ["process", "--video", str(mp4), "--gps", "g.csv", "--camera", str(camera), "--osm", "m.osm",
            "--out", str(tmp_path / "out"), "--quiet"]  # fmt: skip
    env = {k: v for k, v in __import__("os").environ.items() if not k.startswith("OPENCV_")}
    done = subprocess.run([sys.executable, "-m", "edge_agent", *args], capture_output=True, text=True, env=env)
    assert done.returncode == 1
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"edge-agent process: video {mp4}: cannot be opened"), lines


def test_frames_sampled_evenly_over_the_video(tmp_path: Path):
    """What ``calibrate vanishing VIDEO`` reads: first and last included, the same frames a full read gives."""
    source = VideoSource(_write(tmp_path / "v.mp4", "mp4v"))
    sampled = source.sample(5)
    assert [i for i, _ in sampled] == [0, 5, 10, 14, 19]
    full = dict(source)
    for i, image in sampled:
        np.testing.assert_array_equal(image, full[i])
    assert [i for i, _ in source.sample(50)] == list(range(20))  # more asked for than there are: all
    with pytest.raises(SourceError, match="at least one frame"):
        source.sample(0)


def test_a_corrupt_sampled_frame_is_left_out(tmp_path: Path):
    path = _write(tmp_path / "m.avi", "MJPG")
    data = bytearray(path.read_bytes())
    k = _jpeg_starts(bytes(data))[10]
    data[k + 150 : k + 250] = bytes(100)
    path.write_bytes(bytes(data))
    assert [i for i, _ in VideoSource(path).sample(3)] == [0, 19]  # frame 10 does not decode


def test_a_stream_without_a_frame_count_is_sampled_without_holding_it_whole(tmp_path: Path, monkeypatch):
    """Some containers (raw H.264, some AVI) give no count: the frames kept are thinned as the stream
    goes (every 2nd, then every 4th: never more than twice the samples asked for), then spread evenly.
    Holding the whole stream would give frames 0, 10 and 19 here."""
    source = VideoSource(_write(tmp_path / "v.mp4", "mp4v"))
    monkeypatch.setattr(source, "frame_count", None)
    sampled = source.sample(3)
    assert [i for i, _ in sampled] == [0, 8, 16]
    full = dict(VideoSource(tmp_path / "v.mp4"))
    for i, image in sampled:
        np.testing.assert_array_equal(image, full[i])
