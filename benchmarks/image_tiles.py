"""The image storage: one JPEG of the whole image (shard schema 2) against JPEG tiles (schema 3), per tile size.
Write side: encode ms and bytes per image; read side: the whole image, and a 400 x 400 window (what the trainer
reads per view) at random positions. One core (OpenCV single-threaded); the layouts are timed in turn, --repeats
rounds, and the best round is shown (the machine may be shared: the least disturbed round is the closest to the
cost itself).

  python benchmarks/image_tiles.py                   # a demo scene view and a textured image, 768 x 1024
  python benchmarks/image_tiles.py --image PHOTO.jpg # your own photo, resized to long side 1024
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from labelgen.shards.jpeg_tiles import DECODE_FLAGS, decode_window, encode_tiles, single_tile
from labelgen.shards.schema import IMAGE_TILE


def demo_view(hw: tuple[int, int]) -> np.ndarray:
    """One view of the synthetic demo scenes (flat textured boxes: easy for JPEG)."""
    from labelgen.demo.dataset import make_demo_dataset

    with tempfile.TemporaryDirectory() as tmp:
        make_demo_dataset(tmp, n_scenes=1, n_images=2, size=hw)
        path = next(Path(tmp).rglob("*.jpg"))
        return cv2.imread(str(path), DECODE_FLAGS)[..., ::-1].copy()


def textured(hw: tuple[int, int], seed: int = 0) -> np.ndarray:
    """Multi-scale coloured noise: detail at every scale, closer to a photo's JPEG cost than the demo."""
    rng = np.random.default_rng(seed)
    image = np.zeros((*hw, 3), np.float32)
    for cell in (64, 16, 4, 1):
        small = rng.normal(0, 1, (hw[0] // cell + 1, hw[1] // cell + 1, 3)).astype(np.float32)
        image += cv2.resize(small, (hw[1], hw[0]), interpolation=cv2.INTER_CUBIC) * (cell ** 0.5) * 6
    return np.clip(image + 128, 0, 255).astype(np.uint8)


def elapsed_ms(fn) -> float:
    start = time.perf_counter()
    fn()
    return (time.perf_counter() - start) * 1e3


def compare(label: str, image: np.ndarray, quality: int, repeats: int, crop: int) -> None:
    H, W = image.shape[:2]
    rng = np.random.default_rng(0)
    windows = [(int(rng.integers(0, H - crop + 1)), int(rng.integers(0, W - crop + 1)), crop, crop) for _ in range(20)]
    params = [cv2.IMWRITE_JPEG_QUALITY, quality]

    def encode_schema2():  # schema 2's writer: the channel flip as a numpy copy
        return cv2.imencode(".jpg", np.ascontiguousarray(image[..., ::-1]), params)[1]

    def encode_one():  # the same JPEG, the flip by cvtColor as encode_tiles does it: the JPEG work alone
        return cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), params)[1]

    one = single_tile(encode_one(), (H, W))
    layouts = {"one JPEG, schema 2": (encode_schema2, one), "one JPEG": (encode_one, one)}
    for tile in sorted({64, IMAGE_TILE, 256}):
        name = f"tiles {tile}" + (" (stored)" if tile == IMAGE_TILE else "")
        layouts[name] = (lambda tile=tile: encode_tiles(image, tile, quality), encode_tiles(image, tile, quality))
    print(f"\n{label}: {H} x {W}, quality {quality}, {crop} x {crop} windows, best of {repeats} rounds")
    print(f"{'layout':19} {'encode ms':>9} {'kB':>7} {'vs one':>6} {'full decode ms':>14} {'window ms':>9}")
    best = {name: [np.inf] * 3 for name in layouts}
    for _ in range(repeats):
        for name, (encode, (data, table)) in layouts.items():
            def full(data=data, table=table):
                return decode_window(data, table, (0, 0, H, W))

            def crops(data=data, table=table):
                return [decode_window(data, table, w) for w in windows]

            rounds = elapsed_ms(encode), elapsed_ms(full), elapsed_ms(crops) / len(windows)
            best[name] = [min(a, b) for a, b in zip(best[name], rounds)]
    for name, (_, (data, _)) in layouts.items():
        encode_ms, full_ms, window_ms = best[name]
        print(f"{name:19} {encode_ms:9.2f} {data.size / 1e3:7.0f} {data.size / one[0].size:6.2f} {full_ms:14.2f} "
              f"{window_ms:9.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--image", type=Path, help="a photo (resized to long side 1024)")
    parser.add_argument("--size", type=int, nargs=2, default=(768, 1024), metavar=("H", "W"))
    parser.add_argument("--quality", type=int, default=95)
    parser.add_argument("--crop", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=15, help="rounds")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    hw = tuple(args.size)
    if args.image is not None:
        photo = cv2.imread(str(args.image), DECODE_FLAGS)
        if photo is None:
            parser.error(f"cannot read {args.image}")
        scale = 1024 / max(photo.shape[:2])
        photo = cv2.resize(photo, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        images = {args.image.name: photo[..., ::-1].copy()}
    else:
        images = {"demo view": demo_view(hw), "textured": textured(hw)}
    for label, image in images.items():
        compare(label, image, args.quality, args.repeats, args.crop)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
