"""Video files through PyAV: tiny videos written by VideoWriter, read back frame by frame; bad files named."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.io.video import VideoWriter, check_stream_options, is_video, probe_video, read_video

av = pytest.importorskip("av")

H, W, N, FPS = 32, 48, 12, 10


def _frame(i: int, shape: tuple[int, int] = (H, W)) -> np.ndarray:
    """Frame i: a flat grey of level 20 * i (flat frames survive lossy coding within a few levels)."""
    return np.full((*shape, 3), 20 * i, np.uint8)


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("video") / "clip.mp4"
    with VideoWriter(path, FPS) as writer:
        for i in range(N):
            writer.write(_frame(i))
    return path


def test_probe_gives_size_rate_and_length(clip: Path) -> None:
    info = probe_video(clip)
    assert (info.width, info.height, info.fps, info.frames, info.codec) == (W, H, Fraction(FPS), N, "h264")
    assert info.duration_s == pytest.approx(N / FPS)
    assert info.to_dict()["fps"] == FPS


def test_frames_come_back_in_order_with_index_time_and_pixels(clip: Path) -> None:
    frames = list(read_video(clip))
    assert [f.index for f in frames] == list(range(N))
    assert [f.time_s for f in frames] == pytest.approx([i / FPS for i in range(N)])
    for f in frames:
        assert f.image.shape == (H, W, 3) and f.image.dtype == np.uint8
        assert np.abs(f.image.astype(int) - 20 * f.index).max() <= 3  # lossy, but a flat frame stays flat


def test_start_stride_and_max_frames_pick_frames(clip: Path) -> None:
    picked = list(read_video(clip, start_s=0.3, stride=4, max_frames=2))
    assert [f.index for f in picked] == [3, 7]
    assert [f.time_s for f in picked] == pytest.approx([0.3, 0.7])
    assert [f.index for f in read_video(clip, stride=5)] == [0, 5, 10]
    with pytest.raises(FreespaceInputError, match="at or after 5 s"):
        list(read_video(clip, start_s=5.0))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [({"start_s": -1.0}, "start time"), ({"stride": 0}, "stride"), ({"max_frames": 0}, "frame limit")],
)
def test_bad_stream_options_are_refused(kwargs: dict, fragment: str) -> None:
    with pytest.raises(FreespaceInputError, match=fragment):
        check_stream_options(**kwargs)


@pytest.mark.parametrize(("suffix", "codec"), [(".avi", "mpeg4"), (".mkv", "h264"), (".mov", "h264")])
def test_other_containers_round_trip(tmp_path: Path, suffix: str, codec: str) -> None:
    path = tmp_path / f"clip{suffix}"
    with VideoWriter(path, 5) as writer:
        for i in range(4):
            writer.write(_frame(i, (16, 16)))
    assert probe_video(path).codec == codec
    assert len(list(read_video(path))) == 4


def test_odd_sizes_are_padded_to_even(tmp_path: Path) -> None:
    path = tmp_path / "odd.mp4"
    image = _frame(5, (15, 17))
    with VideoWriter(path, 5) as writer:
        writer.write(image)
        writer.write(image)
    (frame, _) = read_video(path)
    assert frame.image.shape == (16, 18, 3)


def test_a_failed_write_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.mp4"
    with pytest.raises(RuntimeError), VideoWriter(path, 5) as writer:
        writer.write(_frame(1))
        raise RuntimeError("stop")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(FreespaceInputError, match="the first was"), VideoWriter(path, 5) as writer:
        writer.write(_frame(1))
        writer.write(_frame(1, (8, 8)))
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(FreespaceInputError, match="no frame"), VideoWriter(path, 5):
        pass
    assert list(tmp_path.iterdir()) == []


def test_bad_writer_arguments(tmp_path: Path) -> None:
    with pytest.raises(FreespaceInputError, match="suffix"):
        VideoWriter(tmp_path / "x.gif", 5)
    with pytest.raises(FreespaceInputError, match="frame rate"):
        VideoWriter(tmp_path / "x.mp4", 0)
    with pytest.raises(FreespaceInputError, match="uint8"), VideoWriter(tmp_path / "x.mp4", 5) as writer:
        writer.write(np.zeros((8, 8, 3), np.float32))


def test_bad_files_are_named(tmp_path: Path, clip: Path, rejects) -> None:
    def read_all(path: Path) -> list:
        return list(read_video(path))

    rejects(read_all, tmp_path / "missing.mp4")
    (tmp_path / "text.mp4").write_text("not a video at all\n" * 20)
    rejects(read_all, tmp_path / "text.mp4", "not a readable video")
    data = clip.read_bytes()
    (tmp_path / "cut.mp4").write_bytes(data[: len(data) // 2])
    rejects(read_all, tmp_path / "cut.mp4")
    # the container intact, the coded frames overwritten: the decoder breaks (or decodes nothing)
    broken = bytearray(data)
    mdat = data.index(b"mdat")
    broken[mdat + 8 : mdat + 8 + 2000] = bytes(range(256)) * 7 + bytes(208)
    (tmp_path / "garbled.mp4").write_bytes(bytes(broken))
    rejects(read_all, tmp_path / "garbled.mp4")
    audio = tmp_path / "tone.wav"
    with av.open(str(audio), "w") as container:
        stream = container.add_stream("pcm_s16le", rate=8000)
        frame = av.AudioFrame.from_ndarray(np.zeros((1, 800), np.int16), format="s16", layout="mono")
        frame.sample_rate = 8000
        for packet in stream.encode(frame):
            container.mux(packet)
    rejects(probe_video, audio, "no video stream")


def test_is_video_goes_by_suffix() -> None:
    assert is_video("a/b.MP4") and is_video("x.mkv") and not is_video("x.png") and not is_video("x.bag")
