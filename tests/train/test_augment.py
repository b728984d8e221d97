"""The shared augmentation pieces: colour jitter, crop offsets and padding, by hand."""

from __future__ import annotations

import numpy as np

from freespace.train.augment import LUMA, crop_offsets, jitter_color, pad_to


def test_jitter_color_off_returns_the_image_and_draws_nothing():
    x = np.random.default_rng(0).random((4, 5, 3), dtype=np.float32)
    rng = np.random.default_rng(1)
    assert jitter_color(x, rng, 0.0) is x
    assert rng.random() == np.random.default_rng(1).random()


def test_jitter_color_by_hand_for_a_grey_image():
    x = np.full((2, 3, 3), 0.5, np.float32)  # grey: contrast and saturation leave it alone, brightness scales it
    b = np.random.default_rng(7).uniform(0.8, 1.2, size=3)[0]
    out = jitter_color(x, np.random.default_rng(7), 0.2)
    assert out.dtype == np.float32 and out.shape == x.shape
    np.testing.assert_allclose(out, np.clip(0.5 * b, 0.0, 1.0), rtol=1e-6)
    assert float(LUMA.sum()) == np.float32(1.0)


def test_crop_offsets_stay_inside_and_draw_only_where_there_is_room():
    rng = np.random.default_rng(0)
    for _ in range(50):
        y0, x0 = crop_offsets(rng, (10, 20), (4, 20))
        assert 0 <= y0 <= 6 and x0 == 0
    rng, ref = np.random.default_rng(3), np.random.default_rng(3)
    assert crop_offsets(rng, (3, 3), (5, 5)) == (0, 0)
    assert rng.random() == ref.random()  # nothing drawn


def test_pad_to_puts_the_array_top_left():
    a = np.arange(6, dtype=np.uint8).reshape(2, 3)
    out = pad_to(a, (3, 4), 255)
    assert out.dtype == np.uint8 and out.shape == (3, 4)
    np.testing.assert_array_equal(out, [[0, 1, 2, 255], [3, 4, 5, 255], [255, 255, 255, 255]])
    rgb = pad_to(np.zeros((1, 1, 3), np.float32), (2, 1), (0.1, 0.2, 0.3))
    np.testing.assert_allclose(rgb[1, 0], [0.1, 0.2, 0.3])
    assert rgb.dtype == np.float32
