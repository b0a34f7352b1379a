"""export-features: a GESS checkpoint's features of a folder or a list of images, in labelgen's or hloc's layout."""
import cv2
import h5py
import numpy as np
import pytest

from labelgen.eval.export_features import export_features


def _write_images(folder):
    rng = np.random.default_rng(0)
    (folder / "sub").mkdir(parents=True)
    cv2.imwrite(str(folder / "a.png"), rng.integers(0, 256, (24, 32, 3), dtype=np.uint8))
    cv2.imwrite(str(folder / "sub" / "b.jpg"), rng.integers(0, 256, (16, 40, 3), dtype=np.uint8))


def test_export_features_from_a_folder(tiny_checkpoint, tmp_path):
    _write_images(tmp_path / "imgs")
    summary = export_features(tiny_checkpoint, tmp_path / "imgs", tmp_path / "f.h5", top_k=20, nms=2,
                              progress=False)
    assert summary["written"] == 2 and summary["skipped"] == [] and "every image file under it" in summary["images"]
    with h5py.File(tmp_path / "f.h5") as h5:
        assert h5.attrs["format"] == "labelgen-features-1" and h5.attrs["top_k"] == 20
        assert set(h5) == {"a.png", "sub"} and "b.jpg" in h5["sub"]
        group = h5["sub/b.jpg"]
        n = group["keypoints"].shape[0]
        assert 0 < n <= 20 and group["descriptors"].shape == (n, 16) and group["scores"].shape == (n,)
        np.testing.assert_array_equal(group["image_size"][()], [40, 16])


def test_export_features_from_a_list_skips_unreadable_images(tiny_checkpoint, tmp_path):
    _write_images(tmp_path / "imgs")
    (tmp_path / "imgs" / "broken.jpg").write_bytes(b"not an image")
    listing = tmp_path / "list.txt"
    listing.write_text("# images\nimgs/a.png\n\nimgs/broken.jpg\n")
    summary = export_features(tiny_checkpoint, listing, tmp_path / "f.h5", progress=False)
    assert summary["written"] == 1 and summary["skipped"][0]["kind"] == "unreadable_image"
    with h5py.File(tmp_path / "f.h5") as h5:
        assert list(h5["imgs"]) == ["a.png"]


def test_export_features_resize_detects_on_the_smaller_grid(tiny_checkpoint, tmp_path):
    _write_images(tmp_path / "imgs")
    export_features(tiny_checkpoint, tmp_path / "imgs", tmp_path / "f.h5", top_k=20, long_side=20,
                    batch_size=2, progress=False)
    with h5py.File(tmp_path / "f.h5") as h5:
        np.testing.assert_array_equal(h5["a.png/image_size"][()], [20, 15])  # 32 x 24 -> 20 x 15
        np.testing.assert_array_equal(h5["sub/b.jpg/image_size"][()], [20, 8])  # 40 x 16 -> 20 x 8
        assert h5.attrs["long_side"] == 20


def test_a_list_names_missing_lines_and_opencv_stays_quiet(tiny_checkpoint, tmp_path, capfd):
    _write_images(tmp_path / "imgs")
    (tmp_path / "imgs" / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    listing = tmp_path / "lists" / "list.txt"
    listing.parent.mkdir()
    listing.write_text("../imgs/a.png\n../imgs/gone.jpg\n../imgs/broken.png\n")  # relative to the list's folder
    summary = export_features(tiny_checkpoint, listing, tmp_path / "f.h5", progress=False)
    skipped = {record["kind"]: record for record in summary["skipped"]}
    assert summary["written"] == 1 and sorted(skipped) == ["missing_input", "unreadable_image"]
    missing = skipped["missing_input"]
    assert "line 2 of list.txt" in missing["message"] and "list's folder" in missing["hint"]
    assert missing["path"] == str(tmp_path / "lists" / "../imgs/gone.jpg")
    assert "WARN" not in capfd.readouterr().err


def test_hloc_layout_is_the_labelgen_layout_carried_onto_the_stored_grid(tiny_checkpoint, tmp_path):
    from labelgen.ops.camera import grid_points

    _write_images(tmp_path / "imgs")
    for layout in ("labelgen", "hloc"):
        export_features(tiny_checkpoint, tmp_path / "imgs", tmp_path / f"{layout}.h5", top_k=20, long_side=20,
                        layout=layout, progress=False)
    with h5py.File(tmp_path / "labelgen.h5") as ours, h5py.File(tmp_path / "hloc.h5") as hloc:
        assert ours.attrs["format"] == "labelgen-features-1" and hloc.attrs["format"] == "hloc"
        for name, native_wh in (("a.png", [32, 24]), ("sub/b.jpg", [40, 16])):
            grid_wh = ours[name]["image_size"][()]
            np.testing.assert_array_equal(hloc[name]["image_size"][()], native_wh)
            carried = grid_points(ours[name]["keypoints"][()], grid_wh[::-1], native_wh[::-1])
            np.testing.assert_allclose(hloc[name]["keypoints"][()], carried, atol=1e-5)
            np.testing.assert_array_equal(hloc[name]["descriptors"][()], ours[name]["descriptors"][()].T)
            assert hloc[name]["keypoints"].attrs["uncertainty"] == pytest.approx(np.mean(np.divide(native_wh, grid_wh)))
            assert ours[name].attrs["image_sha256"] == hloc[name].attrs["image_sha256"]
