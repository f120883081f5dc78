"""Traverse: lazy decoding, ordering, metadata validation, fingerprints, subsets, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from placebench.errors import (
    DatasetNotFoundError,
    EmptyDatasetError,
    ImageDecodeError,
    MetadataError,
    PlacebenchError,
)
from placebench.traverse import Traverse, decode_image, list_images


def _img(path: Path, value: int, size=(6, 8), mode="RGB") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.full((*size, 3), value, np.uint8)
    img = Image.fromarray(arr)
    if mode != "RGB":
        img = img.convert(mode)
    img.save(path)
    return path


@pytest.fixture
def folder(tmp_path):
    for i in (0, 1, 2, 10, 11):
        _img(tmp_path / "t" / f"img{i}.png", i * 10)
    return tmp_path / "t"


def test_folder_natural_order_and_decoding(folder):
    t = Traverse.from_folder(folder)
    assert len(t) == 5 and t.name == "t"
    assert [Path(p).name for p in t.paths] == ["img0.png", "img1.png", "img2.png", "img10.png", "img11.png"]
    frame = t[3]
    assert frame.dtype == np.uint8 and frame.shape == (6, 8, 3) and int(frame[0, 0, 0]) == 100
    assert int(t[-1][0, 0, 0]) == 110
    assert [int(f[0, 0, 0]) for f in t] == [0, 10, 20, 100, 110]
    with pytest.raises(IndexError, match="has 5 images"):
        t[5]
    with pytest.raises(TypeError, match="subset"):
        t[1:3]


def test_grey_rgba_and_resize(tmp_path):
    p_grey = _img(tmp_path / "g.png", 77, mode="L")
    p_rgba = _img(tmp_path / "a.png", 33, mode="RGBA")
    t = Traverse.from_paths([p_grey, p_rgba], image_size=(3, 5))
    assert t[0].shape == (3, 5, 3) and int(t[0][1, 1, 2]) == 77 and t[1].shape == (3, 5, 3)
    assert decode_image(p_grey).shape == (6, 8, 3)
    with pytest.raises(ValueError, match="image_size must be positive"):
        Traverse.from_paths([p_grey], image_size=(0, 4))


def test_decoding_is_lazy(tmp_path):
    good = _img(tmp_path / "0.png", 1)
    bad = tmp_path / "1.png"
    bad.write_bytes(b"\x89PNG broken")
    t = Traverse.from_paths([good, bad])  # constructing does not decode
    assert int(t[0][0, 0, 0]) == 1
    with pytest.raises(ImageDecodeError, match=r"1\.png") as info:
        t[1]
    assert isinstance(info.value, PlacebenchError) and isinstance(info.value, OSError)


def test_missing_files_and_folders(tmp_path):
    p = _img(tmp_path / "0.png", 1)
    with pytest.raises(DatasetNotFoundError, match=r"image file .*nope\.png' does not exist \(and 1 more\)"):
        Traverse.from_paths([p, tmp_path / "nope.png", tmp_path / "nope2.png"])
    lazy = Traverse.from_paths([tmp_path / "gone.png"], check_exists=False)
    with pytest.raises(DatasetNotFoundError, match=r"gone\.png"):
        lazy[0]
    with pytest.raises(DatasetNotFoundError, match="does not exist or is not a directory"):
        Traverse.from_folder(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no images here")
    (tmp_path / "empty" / "._Image000.jpg").write_bytes(b"macOS resource fork")
    with pytest.raises(EmptyDatasetError, match="holds no images"):
        list_images(tmp_path / "empty")
    with pytest.raises(EmptyDatasetError, match="has no images"):
        Traverse.from_paths([])


def test_metadata_columns_and_views(tmp_path):
    paths = [_img(tmp_path / f"{i}.png", i) for i in range(3)]
    t = Traverse.from_paths(paths, east=[1.0, 2.0, 3.0], north=[4, 5, 6], timestamp=[0.0, 3.0, 6.0],
                            scenes=[{"park"}, ["lake", "park"], "street"])
    assert t.has_positions and t.positions.tolist() == [[1, 4], [2, 5], [3, 6]]
    assert t.timestamps.tolist() == [0.0, 3.0, 6.0]
    assert t.scene_labels == [frozenset({"park"}), frozenset({"lake", "park"}), frozenset({"street"})]
    assert list(t.metadata.columns) == ["path", "east", "north", "timestamp", "scenes"]
    plain = Traverse.from_paths(paths)
    assert plain.positions is None and plain.scene_labels is None and plain.timestamps is None


@pytest.mark.parametrize(("columns", "message"), [
    ({"east": [0.0, np.nan], "north": [0.0, 1.0]}, "column 'east' has 1 non-finite value.*first at image 1"),
    ({"east": [0.0, 1.0], "north": [np.inf, 1.0]}, "column 'north' has 1 non-finite"),
    ({"timestamp": [0.0, -np.inf]}, "column 'timestamp'"),
    ({"east": [0.0, 1.0]}, "has 'east' but not its partner"),
    ({"east": ["a", "b"], "north": [0.0, 1.0]}, "must be numeric"),
    ({"east": [0.0], "north": [0.0, 1.0]}, "column 'east' has 1 values for 2 images"),
    ({"scenes": [{"a"}, 3]}, "scene labels of image 1 must be a set of class names"),
])
def test_bad_metadata(tmp_path, columns, message):
    paths = [_img(tmp_path / f"{i}.png", i) for i in range(2)]
    with pytest.raises(MetadataError, match=message):
        Traverse.from_paths(paths, **columns)


def test_metadata_frame_needs_path_column():
    with pytest.raises(MetadataError, match="'path' column"):
        Traverse(pd.DataFrame({"east": [0.0]}))
    with pytest.raises(MetadataError, match="image 0 has no path and no frame function"):
        Traverse(pd.DataFrame({"path": [None]}))


def test_fingerprint_is_stable_and_sensitive(tmp_path):
    paths = [_img(tmp_path / f"{i}.png", i) for i in range(3)]
    a = Traverse.from_paths(paths, root=tmp_path, east=[0, 1, 2], north=[0, 0, 0])
    b = Traverse.from_paths(paths, root=tmp_path, east=[0, 1, 2], north=[0, 0, 0])
    assert a.fingerprint() == b.fingerprint() and len(a.fingerprint()) == 16
    assert a.fingerprint() != Traverse.from_paths(paths, root=tmp_path, east=[0, 1, 3], north=[0, 0, 0]).fingerprint()
    assert a.fingerprint() != Traverse.from_paths(paths, root=tmp_path, east=[0, 1, 2], north=[0, 0, 0],
                                                  image_size=(2, 2)).fingerprint()
    assert a.fingerprint() != Traverse.from_paths(paths[::-1], root=tmp_path, east=[0, 1, 2],
                                                  north=[0, 0, 0]).fingerprint()
    # a copy of the same tree elsewhere has the same fingerprint (paths are taken relative to the root)
    import shutil

    other = Path(shutil.copytree(tmp_path, tmp_path.parent / (tmp_path.name + "_copy")))
    c = Traverse.from_paths([other / Path(p).name for p in paths], root=other, east=[0, 1, 2], north=[0, 0, 0])
    assert c.fingerprint() == a.fingerprint()


def test_function_traverse_and_subset():
    def frame(i: int) -> np.ndarray:
        return np.full((4, 4, 3), i, np.uint8)

    t = Traverse.from_function(6, frame, fingerprint_source="ramp-v1", name="gen", east=np.arange(6.0),
                               north=np.zeros(6), scenes=None)
    assert len(t) == 6 and int(t[4][0, 0, 0]) == 4 and t.paths == [None] * 6
    assert Traverse.from_function(6, frame, fingerprint_source="ramp-v1", name="gen", east=np.arange(6.0),
                                  north=np.zeros(6)).fingerprint() == t.fingerprint()
    assert Traverse.from_function(6, frame, fingerprint_source="ramp-v2").fingerprint() != t.fingerprint()
    resized = Traverse.from_function(2, frame, fingerprint_source="x", image_size=(2, 3))
    assert resized[1].shape == (2, 3, 3)
    sub = t.subset([5, 1])
    assert len(sub) == 2 and int(sub[0][0, 0, 0]) == 5 and sub.positions[:, 0].tolist() == [5.0, 1.0]
    assert sub.fingerprint() != t.fingerprint()
    with pytest.raises(IndexError, match=r"\[0, 6\)"):
        t.subset([6])
    with pytest.raises(MetadataError, match="has 5 values for 6 frames"):
        Traverse.from_function(6, frame, fingerprint_source="x", east=np.arange(5.0), north=np.zeros(5))


def test_large_traverse_is_cheap(tmp_path):
    """250,000 images: metadata rows only, nothing decoded, nothing opened."""
    paths = [f"{tmp_path}/{i:06d}.jpg" for i in range(250_000)]
    t = Traverse.from_paths(paths, check_exists=False, east=np.arange(250_000.0), north=np.zeros(250_000))
    assert len(t) == 250_000 and t.positions.shape == (250_000, 2)
    assert t.metadata.memory_usage(deep=False).sum() < 250_000 * 8 * 4
    assert len(t.subset(np.arange(0, 250_000, 1000))) == 250


def test_sixteen_bit_grayscale_is_scaled_not_clipped(tmp_path):
    """Issue 21, item 4: a 16-bit PNG (Pillow mode I;16) of mean 92.5 * 257 decodes to mean 92.5, not ~250
    (Pillow's convert("RGB") clips every value above 255 to white); 0 and 65535 map to 0 and 255."""
    values = np.array([[0, 65535], [92 * 257, 93 * 257]], dtype=np.uint16)
    Image.fromarray(values).save(tmp_path / "g16.png")
    with Image.open(tmp_path / "g16.png") as img:
        assert img.mode == "I;16"
    got = decode_image(tmp_path / "g16.png")
    assert got.shape == (2, 2, 3) and got.dtype == np.uint8
    assert got[..., 0].tolist() == [[0, 255], [92, 93]] and (got[..., 0] == got[..., 2]).all()
    ramp = (np.arange(256 * 8, dtype=np.uint32).reshape(8, 256) * 32 % 65536).astype(np.uint16)
    Image.fromarray(ramp).save(tmp_path / "ramp.png")
    expected = np.round(ramp / 257.0)
    assert np.abs(decode_image(tmp_path / "ramp.png")[..., 1] - expected).max() <= 0.5


def test_float_and_32_bit_pixels_are_refused_naming_the_mode(tmp_path):
    Image.fromarray(np.full((2, 2), 3.5, np.float32)).save(tmp_path / "f.tif")
    with pytest.raises(ImageDecodeError, match=r"f\.tif'.*mode F \(32-bit float pixels\) has no fixed range"):
        decode_image(tmp_path / "f.tif")
