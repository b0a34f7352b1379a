import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from labelgen import open_dataset
from labelgen.cli import main
from labelgen.engine.run import run
from labelgen.engine.run_recipe import load_run_config
from labelgen.errors import ConfigError, InputError
from labelgen.io.colmap import Covisibility, index_colmap
from labelgen.io.manifest import read_pairs
from labelgen.io.megadepth import index_megadepth
from labelgen.io.sample import load_sample

from .conftest import MEGADEPTH, object_array, write_colmap_array, write_h5, write_jpg

pycolmap = pytest.importorskip("pycolmap")

HW = (16, 24)
RECIPE = Path(__file__).resolve().parents[2] / "pipelines" / "colmap.yaml"
# image -> (camera id, xyzw quaternion, translation, 3D point ids it sees)
IMAGES = {
    "a.jpg": (1, [0.1, 0.2, 0.3, 0.9], [1.0, 2.0, 3.0], [1, 2, 3, 4, 5, 6]),
    "b.jpg": (1, [0.0, -0.1, 0.05, 1.0], [0.5, 0.0, 2.0], [4, 5, 6, 7, 8]),
    "sub/c.jpg": (3, [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 4.0], [5, 10, 11, 12]),
    "d.jpg": (2, [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 4.0], [1, 2, 5]),
}
CAMERAS = {1: ("PINHOLE", [20.0, 21.0, 12.0, 8.0]), 2: ("SIMPLE_RADIAL", [20.0, 12.0, 8.0, 0.05]),
           3: ("SIMPLE_RADIAL", [22.0, 11.5, 7.5, 0.0])}


def kinds(result):
    return {p["name"]: p["kind"] for p in result.problems}


def rotation(xyzw) -> np.ndarray:
    x, y, z, w = np.asarray(xyzw, np.float64) / np.linalg.norm(xyzw)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def build_model(images=IMAGES, cameras=CAMERAS, hw=HW, points=None):
    """A reconstruction with a 2D point per observation and 3D points at (k / 10, 0, 5 + k)."""
    model = pycolmap.Reconstruction()
    for camera_id, (kind, params) in cameras.items():
        model.add_camera_with_trivial_rig(pycolmap.Camera(model=kind, width=hw[1], height=hw[0], params=params,
                                                          camera_id=camera_id))
    tracks = {}
    for image_id, (name, (camera_id, quat, t, seen)) in enumerate(images.items(), start=1):
        points2D = pycolmap.Point2DList([pycolmap.Point2D(np.array([1.0 + k, 2.0])) for k in range(len(seen))])
        image = pycolmap.Image(name=name, points2D=points2D, camera_id=camera_id, image_id=image_id)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(quat) / np.linalg.norm(quat)), np.asarray(t, float))
        model.add_image_with_trivial_frame(image, pose)
        for index, point in enumerate(seen):
            tracks.setdefault(point, []).append((image_id, index))
    for point, elements in sorted(tracks.items()):
        track = pycolmap.Track()
        for image_id, index in elements:
            track.add_element(image_id, index)
        xyz = (points or {}).get(point, np.array([point / 10, 0.0, 5.0 + point]))
        model.add_point3D_with_id(point, pycolmap.Point3D(xyz=xyz, track=track))
    return model


def write_scene(root, model, *, text=False, depth=2.0):
    """root/sparse (binary or text), root/images/<name>, root/stereo/depth_maps/<name>.geometric.bin."""
    (root / "sparse").mkdir(parents=True, exist_ok=True)
    (model.write_text if text else model.write)(str(root / "sparse"))
    for k, image in enumerate(model.images.values()):
        write_jpg(root / "images" / image.name, HW, seed=k)
        write_colmap_array(root / "stereo" / "depth_maps" / f"{image.name}.geometric.bin", np.full(HW, depth))
    return root


@pytest.fixture
def scene(tmp_path):
    return write_scene(tmp_path / "scene", build_model())


def test_K_pose_depth_and_names_from_a_binary_model(scene):
    result = index_colmap(scene)
    assert [r.name for r in result.records] == ["a", "b", "sub/c"]
    a, _, c = result.records
    np.testing.assert_array_equal(a.K, [[20, 0, 12], [0, 21, 8], [0, 0, 1]])
    np.testing.assert_array_equal(c.K, [[22, 0, 11.5], [0, 22, 7.5], [0, 0, 1]])  # radial with k = 0: accepted
    for record, (_, quat, t, _) in zip(result.records, IMAGES.values()):
        np.testing.assert_allclose(record.pose[:3, :3], rotation(quat), atol=1e-12)
        np.testing.assert_allclose(record.pose[:3, 3], t)
        np.testing.assert_array_equal(record.pose[3], [0, 0, 0, 1])
    assert (c.image, c.depth, c.depth_format) == ("images/sub/c.jpg", "stereo/depth_maps/sub/c.jpg.geometric.bin",
                                                   "colmap")
    assert a.source == {"colmap": "sparse", "image_id": 1}
    assert kinds(result) == {"d": "distorted_camera"}
    assert "colmap image_undistorter" in result.problems[0]["hint"]


def test_pose_convention_pinned_against_images_txt(scene):
    """pycolmap's rotation.quat is x, y, z, w; images.txt writes QW QX QY QZ TX TY TZ."""
    model = pycolmap.Reconstruction(str(scene / "sparse"))
    model.write_text(str(scene / "sparse"))
    lines = [line for line in (scene / "sparse" / "images.txt").read_text().splitlines() if not line.startswith("#")]
    records = {r.name: r for r in index_colmap(scene).records}
    for line in lines[::2]:
        fields = line.split()
        qw, qx, qy, qz, tx, ty, tz = map(float, fields[1:8])
        name = fields[9].rsplit(".", 1)[0]
        quat = model.images[int(fields[0])].cam_from_world().rotation.quat
        np.testing.assert_allclose(quat, [qx, qy, qz, qw], atol=1e-12)
        if name in records:  # D2-Net's preprocess_scene.py: w, x, y, z = qvec
            np.testing.assert_allclose(records[name].pose[:3, :3], rotation([qx, qy, qz, qw]), atol=1e-12)
            np.testing.assert_allclose(records[name].pose[:3, 3], [tx, ty, tz], atol=1e-12)


def test_text_and_legacy_three_file_models_read_like_binary(scene, tmp_path):
    binary = index_colmap(scene)
    text = write_scene(tmp_path / "text", build_model(), text=True)
    legacy = write_scene(tmp_path / "legacy", build_model())
    for name in ("rigs.bin", "frames.bin"):
        (legacy / "sparse" / name).unlink()
    for other in (index_colmap(text), index_colmap(legacy)):
        assert [r.name for r in other.records] == [r.name for r in binary.records]
        for mine, theirs in zip(other.records, binary.records):
            np.testing.assert_allclose(mine.pose, theirs.pose, atol=1e-12)
            np.testing.assert_array_equal(mine.K, theirs.K)
        assert other.pairs == binary.pairs


def test_overlaps_are_the_hand_counted_shares_of_3d_points(scene):
    result = index_colmap(scene)
    # a sees 1-6, b 4-8, c 5, 10-12: a-b share 4, 5, 6; a-c and b-c share 5
    assert result.pairs == [("a", "b", 0.5), ("a", "sub/c", pytest.approx(1 / 6)), ("b", "sub/c", 0.2)]
    assert result.directed_overlaps == {("a", "b"): (0.5, 0.6), ("a", "sub/c"): (pytest.approx(1 / 6), 0.25),
                                        ("b", "sub/c"): (0.2, 0.25)}
    assert index_colmap(scene, min_overlap=0.2).pairs == [("a", "b", 0.5)]
    assert index_colmap(scene, max_overlap=0.2).pairs == [("a", "sub/c", pytest.approx(1 / 6)), ("b", "sub/c", 0.2)]
    with pytest.raises(ConfigError):
        index_colmap(scene, min_overlap=0.6, max_overlap=0.5)


def test_d2net_scale_ratio_on_a_constructed_case(tmp_path):
    """Two cameras looking down z: depths 4 and 8 in a (f 20), 6 and 10 in b (mean focal (30 + 50) / 2):
    normalised 0.2, 0.4 and 0.15, 0.25, ratios 4/3 and 1.6, so D2-Net's min is 4/3."""
    images = {"a.jpg": (1, [0, 0, 0, 1.0], [0, 0, 0], [1, 2]), "b.jpg": (2, [0, 0, 0, 1.0], [0, 0, 2.0], [1, 2])}
    cameras = {1: ("PINHOLE", [20.0, 20.0, 12.0, 8.0]), 2: ("PINHOLE", [30.0, 50.0, 12.0, 8.0])}
    model = build_model(images, cameras, points={1: np.array([0.0, 0, 4]), 2: np.array([1.0, 0, 8])})
    root = write_scene(tmp_path / "s", model)
    kept = [model.images[k] for k in sorted(model.images)]
    assert Covisibility.of(model, kept).scale_ratio(0, 1) == pytest.approx(4 / 3)
    assert index_colmap(root, max_scale_ratio=1.34).pairs == [("a", "b", 1.0)]
    assert index_colmap(root, max_scale_ratio=1.3).pairs == []
    assert index_colmap(root).pairs == [("a", "b", 1.0)]
    with pytest.raises(ConfigError):
        index_colmap(root, max_scale_ratio=0.5)


def test_bad_depth_maps_and_missing_images_cost_their_sample(scene):
    maps = scene / "stereo" / "depth_maps"
    data = (maps / "a.jpg.geometric.bin").read_bytes()
    (maps / "a.jpg.geometric.bin").write_bytes(data[:-10])                      # shorter than its header says
    (maps / "b.jpg.geometric.bin").write_bytes(b"100000&10000&1&" + data[8:])   # 10^9 pixels claimed
    (scene / "images" / "sub" / "c.jpg").unlink()                              # listed in the model, not on disk
    result = index_colmap(scene)
    assert result.records == [] and result.pairs == []
    assert kinds(result) == {"a": "truncated_depth", "b": "too_many_pixels", "sub/c": "missing_image",
                             "d": "distorted_camera"}
    assert all(p["path"] and p["message"] for p in result.problems)


def test_nan_and_negative_depth_are_invalid_pixels_and_an_all_invalid_map_fails_its_sample(scene):
    maps = scene / "stereo" / "depth_maps"
    depth = np.full(HW, 2.0)
    depth[0, :2] = [np.nan, -3.0]
    write_colmap_array(maps / "a.jpg.geometric.bin", depth)
    write_colmap_array(maps / "b.jpg.geometric.bin", np.where(np.eye(*HW) > 0, np.nan, -1.0))
    a, b, _ = index_colmap(scene).records  # headers are fine: the values are read when a sample is loaded
    loaded = load_sample(a, scene).depth
    assert (loaded[0, :2] == 0).all() and (loaded[1:] == 2).all()
    with pytest.raises(InputError) as err:
        load_sample(b, scene)
    assert err.value.kind == "no_valid_depth" and "b.jpg.geometric.bin" in str(err.value)


def test_photometric_h5_and_npy_depth_and_a_size_unlike_the_camera(scene):
    maps = scene / "stereo" / "depth_maps"
    (maps / "a.jpg.geometric.bin").rename(maps / "a.jpg.photometric.bin")
    (maps / "b.jpg.geometric.bin").unlink()
    write_h5(maps / "b.h5", np.full((8, 12), 2.0))                  # half size, same aspect: resampled later
    (maps / "sub" / "c.jpg.geometric.bin").unlink()
    np.save(maps / "sub" / "c.npy", np.full((16, 16), 2.0, np.float32))   # not the camera's aspect
    result = index_colmap(scene)
    assert [(r.name, r.depth_format) for r in result.records] == [("a", "colmap"), ("b", "h5")]
    assert kinds(result) == {"sub/c": "aspect_mismatch", "d": "distorted_camera"}
    (maps / "a.jpg.photometric.bin").unlink()
    assert kinds(index_colmap(scene))["a"] == "missing_depth"


FISHEYE_MODELS = ("OPENCV_FISHEYE", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "THIN_PRISM_FISHEYE",
                  "RAD_TAN_THIN_PRISM_FISHEYE")
ZERO_DISTORTION_PINHOLES = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV", "FOV",
                            "SIMPLE_DIVISION", "DIVISION")


@pytest.mark.parametrize("model_name", FISHEYE_MODELS + ZERO_DISTORTION_PINHOLES)
def test_a_fisheye_camera_is_distorted_even_with_zero_distortion(model_name, tmp_path):
    """pycolmap's is_undistorted() holds for every model whose extra parameters are 0, but a fisheye model
    then still projects equidistantly (r = f theta): its images must not get the pinhole K."""
    camera = pycolmap.Camera.create_from_model_id(1, getattr(pycolmap.CameraModelId, model_name), 20.0, HW[1], HW[0])
    params = np.array(camera.params, float)
    params[camera.extra_params_idxs()] = 0.0
    assert pycolmap.Camera(model=model_name, width=HW[1], height=HW[0], params=params).is_undistorted()
    images = {"a.jpg": (1, *IMAGES["a.jpg"][1:]), "b.jpg": (1, *IMAGES["b.jpg"][1:])}
    result = index_colmap(write_scene(tmp_path / "s", build_model(images, {1: (model_name, list(params))})))
    if model_name in FISHEYE_MODELS:
        assert not result.records and kinds(result) == {"a": "distorted_camera", "b": "distorted_camera"}
        assert "not a pinhole's" in result.problems[0]["message"] and "image_undistorter" in result.problems[0]["hint"]
    else:
        assert [r.name for r in result.records] == ["a", "b"] and not result.problems


def test_a_model_without_images_stops_the_index_naming_it(tmp_path):
    root = tmp_path / "s"
    (root / "sparse").mkdir(parents=True)
    (root / "images").mkdir()
    pycolmap.Reconstruction().write(str(root / "sparse"))
    with pytest.raises(InputError) as err:
        index_colmap(root)
    assert err.value.kind == "empty_model" and err.value.path == str(root / "sparse")
    assert "--sparse" in err.value.hint


def test_resized_image_is_refused_for_its_camera(scene):
    write_jpg(scene / "images" / "a.jpg", (32, 48))
    result = index_colmap(scene, scene="s1")
    assert kinds(result) == {"s1/a": "bad_intrinsics", "s1/d": "distorted_camera"}
    assert "camera 1 is 24x16" in result.problems[0]["message"]


def test_image_names_leaving_the_image_folder_are_refused(tmp_path):
    images = {"../a.jpg": IMAGES["a.jpg"], "/tmp/b.jpg": IMAGES["b.jpg"], "c.jpg": IMAGES["sub/c.jpg"]}
    model = build_model(images)
    (tmp_path / "s" / "sparse").mkdir(parents=True)
    model.write(str(tmp_path / "s" / "sparse"))
    write_jpg(tmp_path / "s" / "images" / "c.jpg", HW)
    write_colmap_array(tmp_path / "s" / "stereo" / "depth_maps" / "c.jpg.geometric.bin", np.full(HW, 2.0))
    result = index_colmap(tmp_path / "s")
    assert [r.name for r in result.records] == ["c"]
    assert kinds(result) == {"../a": "outside_root", "/tmp/b": "outside_root"}


def test_truncated_or_missing_model_stops_the_index(scene):
    points = scene / "sparse" / "points3D.bin"
    original = points.read_bytes()
    points.write_bytes(original[:-3])  # pycolmap itself reads this without complaint
    with pytest.raises(InputError) as err:
        index_colmap(scene)
    assert err.value.kind == "truncated_model" and "points3D.bin" in str(err.value)
    points.write_bytes(original)
    images = scene / "sparse" / "images.bin"
    images.write_bytes(images.read_bytes()[:40])
    with pytest.raises(InputError) as err:
        index_colmap(scene)
    assert err.value.kind in ("unreadable_model", "truncated_model")
    assert err.value.path.startswith(str(scene / "sparse")) and "colmap model_converter" in err.value.hint
    shutil.rmtree(scene / "sparse")
    (scene / "sparse" / "0").mkdir(parents=True)
    with pytest.raises(ConfigError) as err:
        index_colmap(scene)
    assert "sparse/0" in err.value.hint


def test_cli_writes_pairs_with_both_directions_and_fails_in_one_line(scene, capsys):
    out = scene / "out" / "c.jsonl"
    assert main(["index", "colmap", "--root", str(scene), "--out", str(out)]) == 0
    assert "samples: 3  pairs: 3  problems: 1 (distorted_camera 1)" in capsys.readouterr().out
    rows = [json.loads(line) for line in out.with_name("c.pairs.jsonl").read_text().splitlines()]
    assert rows[0] == {"i": "a", "j": "b", "overlap": 0.5, "overlap_i": 0.5, "overlap_j": 0.6}
    assert len(read_pairs(out.with_name("c.pairs.jsonl"))) == 3
    (scene / "sparse" / "cameras.bin").write_bytes(b"\0" * 5)
    assert main(["index", "colmap", "--root", str(scene), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"labelgen index: error: {scene / 'sparse' / 'cameras.bin'}: 5 bytes, which end inside "
                          "its record count")
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_wrong_images_or_depth_folder_names_the_flag_of_each_command(scene, capsys):
    """`labelgen index colmap --images nope` said "input.images ... is not a folder", a key it has no flag for."""
    out = scene / "out" / "c.jsonl"
    for flag in ("--images", "--depth"):
        assert main(["index", "colmap", "--root", str(scene), flag, "nope", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"labelgen index: error: the {flag[2:]} folder {scene / 'nope'} is not a folder")
        assert f"labelgen index colmap: {flag}; labelgen run: --set input.{flag[2:]}=..." in err


def test_a_folder_outside_the_root_names_the_flag_not_the_run_key(scene, tmp_path, capsys):
    """`labelgen index colmap --images /outside` said "input.images ... lies outside the data root"."""
    out = scene / "out" / "c.jsonl"
    for flag in ("--sparse", "--images", "--depth"):
        assert main(["index", "colmap", "--root", str(scene), flag, str(tmp_path), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"labelgen index: error: the {flag[2:]} folder {tmp_path} lies outside the data root")
        assert f"labelgen index colmap: {flag}; labelgen run: --set input.{flag[2:]}=..." in err
        assert len(err.strip().splitlines()) == 1


MD_IMAGES = {"a.jpg": (1, [0.1, 0.2, 0.3, 0.9], [1.0, 2.0, 3.0], [1, 2, 3, 4, 5, 6]),
             "b.jpg": (2, [0.0, -0.1, 0.05, 1.0], [0.5, 0.0, 2.0], [4, 5, 6, 7, 8]),
             "c.jpg": (1, [0.02, 0.0, 0.0, 1.0], [0.0, 0.1, 4.0], [5, 10, 11, 12]),
             "e.jpg": (2, [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [6, 7, 8])}
MD_CAMERAS = {1: ("PINHOLE", [20.0, 21.0, 12.0, 8.0]), 2: ("PINHOLE", [18.0, 18.5, 11.0, 8.5])}


def d2net_scene_info(sparse_txt, scene: str, with_depth: set) -> dict:
    """What D2-Net's megadepth_utils/preprocess_scene.py stores, computed from the model's text files:
    K from PINHOLE params, pose from QW QX QY QZ TX TY TZ, overlap[i, j] = |shared| / |points of i|."""
    cameras = {}
    for line in (sparse_txt / "cameras.txt").read_text().splitlines():
        if not line.startswith("#"):
            fields = line.split()
            fx, fy, cx, cy = map(float, fields[4:8])
            cameras[int(fields[0])] = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    lines = [line for line in (sparse_txt / "images.txt").read_text().splitlines() if not line.startswith("#")]
    names, intrinsics, poses, points = [], [], [], []
    for header, observations in zip(lines[::2], lines[1::2]):
        fields = header.split()
        qw, qx, qy, qz, *t = map(float, fields[1:8])
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rotation([qx, qy, qz, qw]), t
        names.append(fields[9])
        intrinsics.append(cameras[int(fields[8])])
        poses.append(pose)
        values = observations.split()
        points.append({int(k) for k in values[2::3] if int(k) != -1})
    n = len(names)
    overlap = np.full((n, n), -1.0)
    for i in range(n):
        for j in range(i + 1, n):
            if names[i] in with_depth and names[j] in with_depth:
                overlap[i, j] = len(points[i] & points[j]) / len(points[i])
                overlap[j, i] = len(points[i] & points[j]) / len(points[j])
    dense = f"{MEGADEPTH.as_posix()}/{scene}/dense0"
    return {"image_paths": object_array([f"Undistorted_SfM/{scene}/images/{name}" for name in names]),
            "depth_paths": object_array([f"{dense}/depths/{name[:-4]}.h5" if name in with_depth else None
                                         for name in names]),
            "intrinsics": object_array(intrinsics), "poses": object_array(poses), "overlap_matrix": overlap}


def test_megadepth_scene_indexed_from_its_sparse_model_equals_the_scene_info_route(tmp_path):
    root, scene = tmp_path, "0001"
    undistorted, dense = root / "Undistorted_SfM" / scene, root / MEGADEPTH / scene / "dense0"
    model = build_model(MD_IMAGES, MD_CAMERAS)
    (undistorted / "sparse").mkdir(parents=True)
    model.write(str(undistorted / "sparse"))
    for name in ("rigs.bin", "frames.bin"):  # MegaDepth's models are COLMAP 3.4 three-file models
        (undistorted / "sparse" / name).unlink()
    for k, name in enumerate(MD_IMAGES):
        for folder in (undistorted / "images", dense / "imgs"):
            write_jpg(folder / name, HW, seed=k)
        if name != "e.jpg":
            write_h5(dense / "depths" / f"{name[:-4]}.h5", np.full(HW, 2.0 + k))
    (tmp_path / "txt").mkdir()
    model.write_text(str(tmp_path / "txt"))
    (root / "scene_info").mkdir()
    np.savez(root / "scene_info" / f"{scene}.npz",
             **d2net_scene_info(tmp_path / "txt", scene, with_depth={"a.jpg", "b.jpg", "c.jpg"}))
    pickled = index_megadepth(root, scene_info="scene_info", trust_pickle=True)
    plain = index_colmap(root, sparse_dir=undistorted / "sparse", images=dense / "imgs", depth=dense / "depths",
                         scene=scene)
    assert [r.name for r in plain.records] == [r.name for r in pickled.records] == ["0001/a", "0001/b", "0001/c"]
    for mine, theirs in zip(plain.records, pickled.records):
        assert (mine.image, mine.depth, mine.depth_format) == (theirs.image, theirs.depth, theirs.depth_format)
        np.testing.assert_allclose(mine.K, theirs.K, atol=1e-12)
        np.testing.assert_allclose(mine.pose, theirs.pose, atol=1e-12)
    assert kinds(plain) == kinds(pickled) == {"0001/e": "missing_depth"}
    assert [(i, j) for i, j, _ in plain.pairs] == [(i, j) for i, j, _ in pickled.pairs]
    np.testing.assert_allclose([o for *_, o in plain.pairs], [o for *_, o in pickled.pairs], atol=1e-12)


def test_a_run_of_the_recipe_writes_the_covisibility_pairs(scene, tmp_path):
    config = load_run_config(RECIPE, [f"input.root={scene}", "input.min_overlap=0", "engine.scheduler=threads",
                                      "engine.workers=1", "keypoints.num_homographies=2", "output.shard_size=2"])
    out = tmp_path / "out"
    result = run(config, out, progress=False)
    assert result.complete and result.report["samples_written"] == 3
    assert open_dataset(out).pairs == [("a", "b", 0.5), ("a", "sub/c", pytest.approx(1 / 6)), ("b", "sub/c", 0.2)]
    rows = read_pairs(out / "manifest.pairs.jsonl")
    assert len(rows) == 3 and json.loads((out / "manifest.pairs.jsonl").read_text().splitlines()[0])["overlap_j"] == 0.6


@pytest.mark.parametrize("override, words", [
    ("input.max_overlap=2", "max_overlap"), ("input.max_scale_ratio=0.5", "max_scale_ratio"),
    ("input.scene_info=scene_info", "valid keys of input with kind=colmap"),
])
def test_recipe_keys_are_checked(override, words):
    with pytest.raises(ConfigError) as err:
        load_run_config(RECIPE, ["input.root=/data", override])
    assert words in str(err.value)
    assert load_run_config(RECIPE, ["input.root=/data", "input.max_scale_ratio=1.5"]).input.max_scale_ratio == 1.5


def test_without_pycolmap_the_kind_says_what_to_install(scene, monkeypatch):
    monkeypatch.setitem(sys.modules, "pycolmap", None)  # import pycolmap now raises ImportError
    with pytest.raises(ConfigError) as err:
        index_colmap(scene)
    assert "labelgen[colmap]" in err.value.hint
