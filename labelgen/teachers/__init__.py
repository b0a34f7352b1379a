"""Teachers inside the run: models that compute a sample's normals or segmentation on the worker's device,
as a stage of the shard task (labelgen/teachers/stage.py), cached by image content (cache.py).

Built in (pip install 'labelgen[teachers]'): teachers.normals.model: moge (MoGe-2, moge.py) and
teachers.segmentation.model: mask2former (transformers, mask2former.py).

Your own teacher (e.g. ODISE): teachers.<role>.model: "my_pkg.odise:OdiseTeacher", a factory called once per
worker process, when the worker starts, as factory(config, checkpoint: Path | None, device: str), config being the role's section
(teachers.<role>.*) and checkpoint teachers.<role>.checkpoint resolved to a local path. It returns an object
whose predict(images uint8 (B, H, W, 3) RGB, same size) gives one dict per image:
  normals:       {"normals": float (H, W, 3)} unit normals in the OpenCV camera frame (x right, y down,
                 z forward) pointing towards the camera, (0, 0, 0) where it has none;
  segmentation:  {"ids": int (H, W) segment ids, 0 = void, "names": {segment id: category name}}, the
                 names mapped through the taxonomy like a segmentation file's.
(The built-in MoGe-2 also takes predict(images, K=(B, 3, 3)) and then adds {"depth": float (H, W) metres,
0 = invalid} for teachers.depth.)

predict is called with one image at a time unless the object has `batch_invariant = True`, its promise that an
image's outputs do not depend on the other images of the call nor on their number (a forward's float
reductions usually do, so outputs would follow teachers.<role>.batch_size otherwise). An output that breaks
this interface (predict raising or returning anything but one dict per image, normals of the wrong shape or
with a pixel no label can use: NaN, beyond float16's range, a non-zero vector shorter than 0.5, or none at
all; segment ids outside int32 or names not keyed by integer ids) fails its sample as bad_teacher_output
naming the teacher. A factory that raises, or a checkpoint that does not load or changed since the run
hashed it, stops the run with one line (labelgen.errors.TeacherError).
"""
