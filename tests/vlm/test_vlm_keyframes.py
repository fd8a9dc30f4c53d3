"""Keyframes from frames/*.png and video.mp4, labelled with their frame index."""

from __future__ import annotations

import base64

import cv2
import numpy as np
import pytest
from PIL import Image

from strep.errors import StrepInputError
from strep.vlm.keyframes import (
    contact_sheet,
    data_url,
    label_frame,
    load_keyframes,
    png_bytes,
    sample_indices,
    video_frame_count,
)


def frame_image(i: int, size=(96, 64)) -> np.ndarray:
    """A grey frame whose brightness encodes its index (to check which frame was read)."""
    w, h = size
    return np.full((h, w, 3), 4 * i, dtype=np.uint8)


def test_sample_indices() -> None:
    assert sample_indices(50, 8) == [0, 7, 14, 21, 28, 35, 42, 49]
    assert sample_indices(3, 8) == [0, 1, 2]
    assert sample_indices(10, 1) == [0]
    assert sample_indices(0, 4) == []


def test_frames_folder_by_index(tmp_path) -> None:
    (tmp_path / "frames").mkdir()
    for i in range(30):
        Image.fromarray(frame_image(i)).save(tmp_path / "frames" / f"{i:04d}.png")
    frames = load_keyframes(tmp_path, count=4)
    assert [f.index for f in frames] == [0, 10, 19, 29]
    assert [int(f.image[40, 50, 0]) for f in frames] == [0, 40, 76, 116]
    assert video_frame_count(tmp_path) == 30


def test_badly_named_frame_is_a_clear_error(tmp_path) -> None:
    (tmp_path / "frames").mkdir()
    Image.fromarray(frame_image(0)).save(tmp_path / "frames" / "first.png")
    with pytest.raises(StrepInputError, match="named by their frame index"):
        load_keyframes(tmp_path)


def test_video_mp4(tmp_path) -> None:
    path = tmp_path / "video.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (96, 64))
    assert writer.isOpened()
    for i in range(20):
        writer.write(frame_image(i * 3))
    writer.release()
    assert video_frame_count(tmp_path) == 20
    frames = load_keyframes(tmp_path, count=3)
    assert [f.index for f in frames] == [0, 10, 19]
    # lossy codec: brightness within a few levels of 4 * 3 * index
    assert [abs(int(f.image[40, 50, 0]) - 12 * f.index) <= 6 for f in frames] == [True] * 3


def test_no_video_gives_no_keyframes(tmp_path) -> None:
    assert load_keyframes(tmp_path) == []
    assert video_frame_count(tmp_path) is None


def test_label_and_contact_sheet() -> None:
    img = frame_image(10, size=(320, 240))
    labelled = label_frame(img, 42)
    changed = np.argwhere((labelled != img).any(axis=-1))
    assert changed.size > 0
    assert changed[:, 0].max() < 60 and changed[:, 1].max() < 160  # top-left corner only
    assert (labelled[100:, 200:] == img[100:, 200:]).all()
    from strep.vlm.keyframes import Keyframe

    sheet = contact_sheet([Keyframe(i, frame_image(i)) for i in range(5)], columns=3, tile_width=96)
    assert sheet.shape == (128, 288, 3)
    assert int(sheet[60, 48 + 96, 0]) == 4  # second tile = frame 1
    assert (sheet[64:, 192:] == 0).all()  # empty slot


def test_png_data_url_round_trip() -> None:
    img = frame_image(7)
    url = data_url(png_bytes(img))
    assert url.startswith("data:image/png;base64,")
    raw = base64.b64decode(url.split(",", 1)[1])
    back = cv2.cvtColor(
        cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )
    assert (back == img).all()
