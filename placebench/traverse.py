"""`Traverse`: one pass along a route, an ordered sequence of lazily decoded images with metadata.

A traverse never decodes an image before it is asked for, and holds one DataFrame row per image (no
per-image Python objects beyond that row), so it serves 10 images and 250,000 alike. Images come either
from files (decoded with Pillow to RGB uint8 ``H x W x 3``) or from a frame function (the synthetic route
renders frames on demand).

Metadata columns (all optional except ``path``):

- ``path``: the image file (``str``), or ``None`` for generated frames;
- ``east``, ``north``: position in metres (UTM or any metric frame), finite floats;
- ``timestamp``: seconds, finite floats;
- ``scenes``: the scene labels of the image, a ``frozenset`` of class names.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image, UnidentifiedImageError

from placebench.errors import DatasetNotFoundError, EmptyDatasetError, ImageDecodeError, MetadataError
from placebench.scene_names import SceneNameError, canonical_scene_name

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".ppm", ".tif", ".tiff", ".webp")
POSITION_COLUMNS = ("east", "north")

FrameFunction = Callable[[int], np.ndarray]


#: Pillow modes of 16-bit unsigned pixels (16-bit grayscale PNG and TIFF)
SIXTEEN_BIT_MODES = ("I;16", "I;16L", "I;16B", "I;16N")
#: Pillow modes whose pixels have no fixed range (32-bit integers, floats): refused rather than guessed
UNSCALED_MODES = {"I": "32-bit integer", "F": "32-bit float"}


def _is_sixteen_bit(img: Image.Image) -> bool:
    # Pillow before 10 opened 16-bit grayscale PNGs as mode "I"; a PNG cannot hold 32-bit pixels
    return img.mode in SIXTEEN_BIT_MODES or (img.mode == "I" and img.format == "PNG")


def mode_note(img: Image.Image) -> str | None:
    """What decoding does to ``img``'s pixel format when it is not plain 8-bit (``None`` otherwise), for
    ``placebench data verify``: 16-bit grayscale is scaled to 8 bits; 32-bit and float pixels are refused."""
    if _is_sixteen_bit(img):
        return f"mode {img.mode} (16-bit grayscale): scaled to 8 bits (v * 255 / 65535, rounded) when decoded"
    if img.mode in UNSCALED_MODES:
        return f"mode {img.mode} ({UNSCALED_MODES[img.mode]} pixels): refused when decoded (no fixed range)"
    return None


def to_rgb8(img: Image.Image, path: str | os.PathLike[str]) -> Image.Image:
    """``img`` as 8-bit RGB. 16-bit grayscale is scaled (``round(v * 255 / 65535)``), never clipped:
    Pillow's own ``convert("RGB")`` clips every value above 255 to white. 32-bit integer and float pixels
    have no fixed range and raise :class:`ImageDecodeError` naming the file and the mode."""
    if _is_sixteen_bit(img):
        values = np.asarray(img).astype(np.int64)
        if values.min(initial=0) < 0 or values.max(initial=0) > 65535:
            raise ImageDecodeError(f"cannot decode image {os.fspath(path)!r}: mode {img.mode} pixels outside "
                                   f"the 16-bit range [0, 65535]")
        grey = ((values * 255 + 32767) // 65535).astype(np.uint8)
        return Image.fromarray(grey, "L").convert("RGB")
    if img.mode in UNSCALED_MODES:
        raise ImageDecodeError(f"cannot decode image {os.fspath(path)!r}: mode {img.mode} "
                               f"({UNSCALED_MODES[img.mode]} pixels) has no fixed range to map to 8 bits; "
                               f"save it with 8 or 16 bits per channel")
    return img.convert("RGB")


def decode_image(path: str | os.PathLike[str], size: tuple[int, int] | None = None) -> np.ndarray:
    """Decode one image file to an RGB uint8 array ``H x W x 3``, resized to ``size = (H, W)`` if given.

    Resizing is bilinear to exactly ``size`` (no crop); 16-bit grayscale is scaled to 8 bits
    (:func:`to_rgb8`); raises :class:`ImageDecodeError` naming the file.
    """
    try:
        with Image.open(path) as img:
            img = to_rgb8(img, path)
            if size is not None and (img.height, img.width) != tuple(size):
                img = img.resize((int(size[1]), int(size[0])), Image.Resampling.BILINEAR)
            return np.asarray(img, dtype=np.uint8)
    except ImageDecodeError:  # to_rgb8's refusal, already naming the file (an OSError: caught first)
        raise
    except FileNotFoundError as exc:
        raise DatasetNotFoundError(f"image file {os.fspath(path)!r} does not exist") from exc
    except Image.DecompressionBombError as exc:
        raise ImageDecodeError(f"cannot decode image {os.fspath(path)!r}: it declares more pixels than Pillow's "
                               f"limit (PIL.Image.MAX_IMAGE_PIXELS = {Image.MAX_IMAGE_PIXELS}), as a decompression "
                               f"bomb would: {exc}") from exc
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise ImageDecodeError(f"cannot decode image {os.fspath(path)!r}: {exc}") from exc


def list_images(folder: str | os.PathLike[str], *, suffixes: Sequence[str] = IMAGE_SUFFIXES) -> list[Path]:
    """The image files directly inside ``folder``, sorted by name with numbers in natural order.

    Raises :class:`DatasetNotFoundError` when the folder is missing and :class:`EmptyDatasetError` when it
    holds no image.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetNotFoundError(f"image folder {str(folder)!r} does not exist or is not a directory")
    # hidden files (macOS "._Image000.jpg" resource forks, ".DS_Store") are not images of the dataset
    files = [p for p in folder.iterdir()
             if p.is_file() and p.suffix.lower() in suffixes and not p.name.startswith(".")]
    if not files:
        raise EmptyDatasetError(f"image folder {str(folder)!r} holds no images ({', '.join(suffixes)})")
    return sorted(files, key=natural_key)


def natural_key(path: Path | str) -> tuple:
    """Sort key that orders ``img2.jpg`` before ``img10.jpg``."""
    import re

    parts = re.split(r"(\d+)", Path(path).name)
    return tuple(int(p) if p.isdigit() else p.lower() for p in parts)


def _validate_metadata(meta: pd.DataFrame, name: str) -> pd.DataFrame:
    present = [c for c in POSITION_COLUMNS if c in meta.columns]
    if len(present) == 1:
        raise MetadataError(f"traverse {name!r}: metadata has {present[0]!r} but not its partner; "
                            f"positions need both {POSITION_COLUMNS}")
    for col in (*present, "timestamp"):
        if col not in meta.columns:
            continue
        try:
            values = meta[col].to_numpy(dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise MetadataError(f"traverse {name!r}: metadata column {col!r} must be numeric") from exc
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise MetadataError(
                f"traverse {name!r}: metadata column {col!r} has {bad.size} non-finite value(s) "
                f"(NaN or inf), first at image {int(bad[0])}; expected finite numbers")
        meta[col] = values
    if "scenes" in meta.columns:
        meta["scenes"] = [_as_label_set(v, name, i) for i, v in enumerate(meta["scenes"])]
    return meta


def _as_label_set(value: object, name: str, index: int) -> frozenset[str]:
    """The image's scene labels as a frozenset of canonical class names (:mod:`placebench.scene_names`)."""
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, (frozenset, set, list, tuple)):
        raise MetadataError(f"traverse {name!r}: scene labels of image {index} must be a set of class names, "
                            f"got {type(value).__name__}")
    try:
        return frozenset(canonical_scene_name(str(v)) for v in value)
    except SceneNameError as exc:
        raise SceneNameError(f"traverse {name!r}: scene labels of image {index}: {exc}") from None


class Traverse(Sequence[np.ndarray]):
    """An ordered sequence of images along a route, decoded lazily.

    Build one with :meth:`from_paths`, :meth:`from_folder` or :meth:`from_function`. ``traverse[i]`` is an
    RGB ``uint8`` array ``H x W x 3`` (resized to ``image_size = (H, W)`` when given); ``traverse.metadata``
    is a DataFrame with one row per image.
    """

    def __init__(self, metadata: pd.DataFrame, *, name: str = "traverse",
                 image_size: tuple[int, int] | None = None, frame_function: FrameFunction | None = None,
                 fingerprint_source: str | None = None, root: str | os.PathLike[str] | None = None) -> None:
        if len(metadata) == 0:
            raise EmptyDatasetError(f"traverse {name!r} has no images")
        if "path" not in metadata.columns:
            raise MetadataError(f"traverse {name!r}: metadata needs a 'path' column")
        if frame_function is None and metadata["path"].isna().any():
            first = int(np.flatnonzero(metadata["path"].isna().to_numpy())[0])
            raise MetadataError(f"traverse {name!r}: image {first} has no path and no frame function")
        if image_size is not None:
            image_size = (int(image_size[0]), int(image_size[1]))
            if min(image_size) <= 0:
                raise ValueError(f"traverse {name!r}: image_size must be positive (H, W), got {image_size}")
        self.name = name
        self.metadata = _validate_metadata(metadata.reset_index(drop=True).copy(), name)
        self.image_size = image_size
        self._frame_function = frame_function
        self._fingerprint_source = fingerprint_source
        self.root = None if root is None else Path(root)
        self._paths = self.metadata["path"].to_numpy()

    # --- construction -------------------------------------------------------------------------------
    @classmethod
    def from_paths(cls, paths: Sequence[str | os.PathLike[str]], *, name: str = "traverse",
                   image_size: tuple[int, int] | None = None, check_exists: bool = True,
                   root: str | os.PathLike[str] | None = None, **columns: Sequence[object]) -> Traverse:
        """A traverse of image files; extra keyword arguments become metadata columns (``east=...``)."""
        paths = [os.fspath(p) for p in paths]
        if check_exists:
            missing = [p for p in paths if not os.path.isfile(p)]
            if missing:
                more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
                raise DatasetNotFoundError(f"traverse {name!r}: image file {missing[0]!r} does not exist{more}")
        meta = pd.DataFrame({"path": pd.Series(paths, dtype=object)})
        for key, values in columns.items():
            if values is None:
                continue
            if len(values) != len(paths):
                raise MetadataError(f"traverse {name!r}: metadata column {key!r} has {len(values)} values "
                                    f"for {len(paths)} images")
            meta[key] = list(values) if key == "scenes" else np.asarray(values)
        return cls(meta, name=name, image_size=image_size, root=root)

    @classmethod
    def from_folder(cls, folder: str | os.PathLike[str], *, name: str | None = None,
                    image_size: tuple[int, int] | None = None, **columns: Sequence[object]) -> Traverse:
        """All images directly inside ``folder`` in natural name order."""
        files = list_images(folder)
        return cls.from_paths(files, name=name or Path(folder).name, image_size=image_size,
                              check_exists=False, root=folder, **columns)

    @classmethod
    def from_function(cls, num_frames: int, frame_function: FrameFunction, *, fingerprint_source: str,
                      name: str = "traverse", image_size: tuple[int, int] | None = None,
                      **columns: Sequence[object]) -> Traverse:
        """A traverse whose frames are produced on demand by ``frame_function(i)``.

        ``fingerprint_source`` must determine the frames (e.g. the generator's parameters and seed).
        """
        meta = pd.DataFrame({"path": pd.Series([None] * int(num_frames), dtype=object)})
        for key, values in columns.items():
            if values is None:
                continue
            if len(values) != num_frames:
                raise MetadataError(f"traverse {name!r}: metadata column {key!r} has {len(values)} values "
                                    f"for {num_frames} frames")
            meta[key] = list(values) if key == "scenes" else np.asarray(values)
        return cls(meta, name=name, image_size=image_size, frame_function=frame_function,
                   fingerprint_source=fingerprint_source)

    # --- sequence protocol ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.metadata)

    def __getitem__(self, index: int) -> np.ndarray:  # type: ignore[override]
        if isinstance(index, slice):
            raise TypeError("Traverse indexing takes one int; use .subset(indices) for a sub-traverse")
        i = int(index)
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"traverse {self.name!r} has {n} images; index {index} is out of range")
        if self._frame_function is not None:
            frame = np.asarray(self._frame_function(i), dtype=np.uint8)
            if self.image_size is not None and frame.shape[:2] != self.image_size:
                img = Image.fromarray(frame).resize(self.image_size[::-1], Image.Resampling.BILINEAR)
                frame = np.asarray(img, dtype=np.uint8)
            return frame
        return decode_image(self._paths[i], self.image_size)

    def __iter__(self) -> Iterator[np.ndarray]:
        for i in range(len(self)):
            yield self[i]

    def __repr__(self) -> str:
        return f"Traverse(name={self.name!r}, images={len(self)}, image_size={self.image_size})"

    # --- metadata views -----------------------------------------------------------------------------
    @property
    def paths(self) -> list[str | None]:
        return list(self._paths)

    @property
    def has_positions(self) -> bool:
        return all(c in self.metadata.columns for c in POSITION_COLUMNS)

    @property
    def positions(self) -> np.ndarray | None:
        """``[N, 2]`` float64 (east, north) in metres, or ``None`` when the traverse has no positions."""
        if not self.has_positions:
            return None
        return self.metadata[list(POSITION_COLUMNS)].to_numpy(dtype=np.float64)

    @property
    def scene_labels(self) -> list[frozenset[str]] | None:
        """Per-image scene label sets, or ``None`` when the traverse has no scene labels."""
        if "scenes" not in self.metadata.columns:
            return None
        return list(self.metadata["scenes"])

    @property
    def timestamps(self) -> np.ndarray | None:
        if "timestamp" not in self.metadata.columns:
            return None
        return self.metadata["timestamp"].to_numpy(dtype=np.float64)

    def subset(self, indices: Sequence[int] | np.ndarray, *, name: str | None = None) -> Traverse:
        """A traverse of the images at ``indices`` (in that order), sharing the same source."""
        idx = np.asarray(indices, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= len(self)):
            raise IndexError(f"traverse {self.name!r}: subset indices must lie in [0, {len(self)})")
        meta = self.metadata.iloc[idx].reset_index(drop=True)
        fn = None
        if self._frame_function is not None:
            parent_fn = self._frame_function
            fn = lambda i: parent_fn(int(idx[i]))  # noqa: E731
        src = None
        if self._fingerprint_source is not None:
            src = self._fingerprint_source + "|subset:" + hashlib.sha256(idx.tobytes()).hexdigest()
        return Traverse(meta, name=name or self.name, image_size=self.image_size, frame_function=fn,
                        fingerprint_source=src, root=self.root)

    def public_view(self, *, image_size: tuple[int, int] | None = None, name: str | None = None) -> Traverse:
        """A traverse of the same frames, metadata and fingerprint source, and nothing else.

        This is what the environment hands a localizer as its database: a fresh object (its metadata a copy,
        so a localizer that mutates it cannot change the episode), with none of the attributes tools hang on
        the original (a synthetic traverse's ``frame_source``). ``image_size`` (default: this traverse's)
        resizes the frames as :meth:`__getitem__` does.
        """
        return Traverse(self.metadata.copy(), name=name or self.name,
                        image_size=self.image_size if image_size is None else image_size,
                        frame_function=self._frame_function, fingerprint_source=self._fingerprint_source,
                        root=self.root)

    def fingerprint(self) -> str:
        """A stable hex digest of what the traverse yields.

        For files: the paths relative to ``root`` (or their names), their sizes, and the resize setting;
        for generated frames: ``fingerprint_source``. Metadata (positions, labels) is included. It does
        not read image content, so it costs one ``stat`` per file.
        """
        h = hashlib.sha256()
        h.update(f"size={self.image_size}".encode())
        if self._fingerprint_source is not None:
            h.update(self._fingerprint_source.encode())
        else:
            for p in self._paths:
                rel = os.path.relpath(p, self.root) if self.root is not None else os.path.basename(p)
                try:
                    size = os.path.getsize(p)
                except OSError:
                    size = -1
                h.update(f"{rel}:{size};".encode())
        for col in sorted(c for c in self.metadata.columns if c != "path"):
            values = self.metadata[col]
            if col == "scenes":
                h.update(";".join(",".join(sorted(s)) for s in values).encode())
            else:
                h.update(np.ascontiguousarray(values.to_numpy(dtype=np.float64)).tobytes())
        return h.hexdigest()[:16]
