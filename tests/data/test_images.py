import cv2
import numpy as np
import pytest

from salientvo.data.images import ImageReadError, list_images, read_rgb, to_rgb_uint8, write_png


def test_grey_rgba_16bit_and_float_images_become_rgb_uint8(tmp_path):
    grey = np.arange(12, dtype=np.uint8).reshape(3, 4)
    assert to_rgb_uint8(grey).shape == (3, 4, 3)
    rgba = np.zeros((3, 4, 4), np.uint8)
    rgba[..., 0] = 200
    assert to_rgb_uint8(rgba)[0, 0].tolist() == [200, 0, 0]
    deep = np.full((3, 4), 65535, np.uint16)
    assert to_rgb_uint8(deep).max() == 255
    assert to_rgb_uint8(np.full((2, 2, 3), 0.5)).tolist()[0][0] == [128, 128, 128]
    # and from files
    cv2.imwrite(str(tmp_path / "grey.png"), grey)
    cv2.imwrite(str(tmp_path / "deep.png"), deep)
    cv2.imwrite(str(tmp_path / "rgba.png"), rgba[..., [2, 1, 0, 3]])  # OpenCV writes BGRA
    for name in ("grey.png", "deep.png", "rgba.png"):
        image = read_rgb(tmp_path / name)
        assert image.dtype == np.uint8 and image.shape == (3, 4, 3)
    assert read_rgb(tmp_path / "rgba.png")[0, 0].tolist() == [200, 0, 0]  # RGB order, not BGR


def test_png_round_trip(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    write_png(tmp_path / "x.png", rgb)
    assert np.array_equal(read_rgb(tmp_path / "x.png"), rgb)


def test_missing_truncated_and_non_images_are_named(tmp_path):
    with pytest.raises(ImageReadError, match=r"nope\.png: image file not found"):
        read_rgb(tmp_path / "nope.png")
    rgb = np.random.default_rng(0).integers(0, 256, (50, 50, 3), dtype=np.uint8)
    _, data = cv2.imencode(".png", rgb)
    (tmp_path / "cut.png").write_bytes(data.tobytes()[:100])
    with pytest.raises(ImageReadError, match=r"cut\.png: cannot decode"):
        read_rgb(tmp_path / "cut.png")
    (tmp_path / "text.jpg").write_text("not an image")
    with pytest.raises(ImageReadError, match=r"text\.jpg: cannot decode"):
        read_rgb(tmp_path / "text.jpg")
    with pytest.raises(FileNotFoundError, match="image folder not found"):
        list_images(tmp_path / "none")
    assert [p.name for p in list_images(tmp_path)] == ["cut.png", "text.jpg"]


def _png_with_bad_colour_profile(rgb: np.ndarray) -> bytes:
    """A PNG holding ``rgb`` with an iCCP chunk libpng warns about (a bogus profile)."""
    import zlib

    import cv2

    png = cv2.imencode(".png", rgb)[1].tobytes()
    profile = b"bogus\x00\x00" + zlib.compress(b"\x00" * 132)
    chunk = b"iCCP" + profile
    framed = len(profile).to_bytes(4, "big") + chunk + zlib.crc32(chunk).to_bytes(4, "big")
    ihdr_end = 8 + 12 + 13  # signature, then the IHDR chunk (13 bytes of data)
    return png[:ihdr_end] + framed + png[ihdr_end:]


def test_a_png_colour_profile_is_dropped_without_a_libpng_warning(tmp_path, capfd):
    from salientvo.data.images import without_png_colour_profile

    rgb = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    path = tmp_path / "profiled.png"
    path.write_bytes(_png_with_bad_colour_profile(rgb))
    assert b"iCCP" in path.read_bytes()
    image = read_rgb(path)
    assert np.array_equal(image, rgb[:, :, ::-1])  # written as BGR, read as RGB
    assert "iCCP" not in capfd.readouterr().err
    stripped = without_png_colour_profile(path.read_bytes())
    assert b"iCCP" not in stripped and stripped.startswith(b"\x89PNG")
    assert without_png_colour_profile(b"not a png iCCP") == b"not a png iCCP"
