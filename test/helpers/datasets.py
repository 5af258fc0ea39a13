"""Synthetic dataset folders in each native layout, with known calibration and ground truth.

Every scene has the same ground truth ``d = 60 + x/16`` (raw, exact in binary and in KITTI's
/256 PNGs), unknown in columns 0–1, and a non-occluded mask that excludes every fifth row (where
the datasets ship one). ``BUILDERS[format](root)`` writes one layout and returns the path to
read it from with the scene names it holds.
"""

import cv2
import numpy as np

from wave_stereo_ros.offline.pfm import write_pfm

HEIGHT, WIDTH = 25, 40
FOCAL = 500.0
BASELINE_M = 0.12
CX_LEFT, CX_RIGHT, CY = 18.0, 24.0, 12.5  # doffs = 6: raw d and published d' differ by 6
UNKNOWN_COLUMNS = 2


def ground_truth(height=HEIGHT, width=WIDTH):
    """Raw disparity of every synthetic scene; NaN where unknown."""
    disparity = np.broadcast_to(60.0 + np.arange(width, dtype=np.float32) / 16.0,
                                (height, width)).copy()
    disparity[:, :UNKNOWN_COLUMNS] = np.nan
    return disparity


def nonocc_mask(height=HEIGHT, width=WIDTH):
    mask = np.ones((height, width), bool)
    mask[4::5] = False
    return mask


def texture(seed, height=HEIGHT, width=WIDTH):
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


def write_rgb(path, rgb):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), rgb[..., ::-1])


def write_middlebury_like(scene, index, gt_dir=None, with_mask=True, gt_name="disp0.pfm",
                          cx_left=CX_LEFT, cx_right=CX_RIGHT, little_endian=True):
    write_rgb(scene / "im0.png", texture(2 * index))
    write_rgb(scene / "im1.png", texture(2 * index + 1))
    (scene / "calib.txt").write_text(
        f"cam0=[{FOCAL} 0 {cx_left}; 0 {FOCAL} {CY}; 0 0 1]\n"
        f"cam1=[{FOCAL} 0 {cx_right}; 0 {FOCAL} {CY}; 0 0 1]\n"
        f"doffs={cx_right - cx_left}\nbaseline={BASELINE_M * 1000}\nwidth={WIDTH}\n"
        f"height={HEIGHT}\nndisp=128\nisint=0\nvmin=60\nvmax=63\n")
    gt_dir = gt_dir or scene
    gt_dir.mkdir(parents=True, exist_ok=True)
    gt = ground_truth()
    write_pfm(gt_dir / gt_name, np.where(np.isfinite(gt), gt, np.inf), little_endian)
    if with_mask:
        mask = np.where(nonocc_mask(), 255, 128).astype(np.uint8)
        mask[:, :UNKNOWN_COLUMNS] = 0
        assert cv2.imwrite(str(gt_dir / "mask0nocc.png"), mask)


def write_kitti_png(path, disparity):
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = np.where(np.isfinite(disparity), np.nan_to_num(disparity) * 256, 0).astype(np.uint16)
    assert cv2.imwrite(str(path), raw)


def projection_text(keys, cx_left=CX_LEFT, cx_right=CX_LEFT, offset=0.0):
    left = [FOCAL, 0, cx_left, offset, 0, FOCAL, CY, 0, 0, 0, 1, 0]
    right = [FOCAL, 0, cx_right, offset - FOCAL * BASELINE_M, 0, FOCAL, CY, 0, 0, 0, 1, 0]
    return "".join(f"{key}: {' '.join(map(str, values))}\n"
                   for key, values in zip(keys, (left, right)))


def make_kitti2015(root):
    split = root / "training"
    for index in range(2):
        frame = f"{index:06d}_10.png"
        write_rgb(split / "image_2" / frame, texture(2 * index))
        write_rgb(split / "image_3" / frame, texture(2 * index + 1))
        write_rgb(split / "image_2" / f"{index:06d}_11.png", texture(9))  # no GT: skipped
        gt = ground_truth()
        write_kitti_png(split / "disp_occ_0" / frame, gt)
        write_kitti_png(split / "disp_noc_0" / frame, np.where(nonocc_mask(), gt, np.nan))
        calib = split / "calib_cam_to_cam" / f"{index:06d}.txt"
        calib.parent.mkdir(parents=True, exist_ok=True)
        calib.write_text("calib_time: 09-Jan-2012\n"
                         + projection_text(("P_rect_02", "P_rect_03"), offset=44.857))
    return root, [f"training/{i:06d}_10" for i in range(2)]


def make_kitti2012(root):
    split = root / "training"
    for index in range(2):
        frame = f"{index:06d}_10.png"
        write_rgb(split / "colored_0" / frame, texture(2 * index))
        write_rgb(split / "colored_1" / frame, texture(2 * index + 1))
        gt = ground_truth()
        write_kitti_png(split / "disp_occ" / frame, gt)
        write_kitti_png(split / "disp_noc" / frame, np.where(nonocc_mask(), gt, np.nan))
        calib = split / "calib" / f"{index:06d}.txt"
        calib.parent.mkdir(parents=True, exist_ok=True)
        calib.write_text(projection_text(("P0", "P1")) + projection_text(("P2", "P3"), 1, 2, 9))
    return root, [f"training/{i:06d}_10" for i in range(2)]


def make_middlebury(root):
    write_middlebury_like(root / "trainingQ" / "Adirondack", 0)
    write_middlebury_like(root / "trainingQ" / "Jadeplant", 1, gt_name="disp0GT.pfm",
                          little_endian=False)
    return root, ["trainingQ/Adirondack", "trainingQ/Jadeplant"]


def make_eth3d(root):
    for index, scene in enumerate(("delivery_area_1l", "electro_1l")):
        write_middlebury_like(root / "two_view_training" / scene, index,
                              gt_dir=root / "two_view_training_gt" / scene, gt_name="disp0GT.pfm")
    return root / "two_view_training", ["delivery_area_1l", "electro_1l"]


def make_sceneflow(root):
    names = []
    for index, sequence in enumerate(("0000", "0001")):
        left = root / "frames_finalpass" / "TRAIN" / "A" / sequence / "left" / "0006.png"
        write_rgb(left, texture(2 * index))
        write_rgb(left.parent.parent / "right" / "0006.png", texture(2 * index + 1))
        pfm = root / "disparity" / "TRAIN" / "A" / sequence / "left" / "0006.pfm"
        pfm.parent.mkdir(parents=True, exist_ok=True)
        gt = ground_truth()
        write_pfm(pfm, np.where(np.isfinite(gt), gt, np.inf), little_endian=bool(index))
        names.append(f"TRAIN/A/{sequence}/0006")
    return root, names


def make_booster(root):
    scene = root / "train" / "balanced" / "Bottle"
    for index in range(2):
        write_rgb(scene / "camera_00" / f"im{index}.png", texture(2 * index))
        write_rgb(scene / "camera_02" / f"im{index}.png", texture(2 * index + 1))
    gt = ground_truth()
    disparity = np.nan_to_num(gt, nan=0.0)
    mask = np.full(gt.shape, 255, np.uint8)
    mask[-1, -1] = 0  # valid disparity but masked out: must become unknown
    np.save(scene / "disp_00.npy", disparity)
    assert cv2.imwrite(str(scene / "mask_00.png"), mask)
    storage = cv2.FileStorage(str(scene / "calib_00-02.xml"), cv2.FILE_STORAGE_WRITE)
    storage.write("proj_matL", np.array([[FOCAL, 0, CX_LEFT, 0], [0, FOCAL, CY, 0], [0, 0, 1, 0]]))
    storage.write("proj_matR", np.array([[FOCAL, 0, CX_RIGHT, -FOCAL * BASELINE_M * 1000],
                                         [0, FOCAL, CY, 0], [0, 0, 1, 0]]))
    storage.release()
    return root, ["train/balanced/Bottle/im0", "train/balanced/Bottle/im1"]


BUILDERS = {"kitti2012": make_kitti2012, "kitti2015": make_kitti2015,
            "middlebury": make_middlebury, "eth3d": make_eth3d, "sceneflow": make_sceneflow,
            "booster": make_booster}
HAS_NONOCC = {"kitti2012", "kitti2015", "middlebury", "eth3d"}


def expected_gt(format):
    gt = ground_truth()
    if format == "booster":
        gt[-1, -1] = np.nan
    return gt
