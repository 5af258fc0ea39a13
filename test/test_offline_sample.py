"""The bundled sample bag: the real Motorcycle pair, its calibration and ground truth."""

import cv2
import numpy as np
import pytest

from wave_stereo_ros.offline import sample
from wave_stereo_ros.offline.evaluate import published_disparity
from wave_stereo_ros.pipeline.bagio import open_reader, read_messages
from wave_stereo_ros.pipeline.image_codec import decode_image
from wave_stereo_ros.pipeline.typestore import deserialize


def test_sample_bag_holds_the_pair_calibration_and_ground_truth(tmp_path):
    assert sample.main([str(tmp_path / "bag")]) == 0
    reader = open_reader(tmp_path / "bag")
    messages = {c.topic: deserialize(raw, c.msgtype)
                for c, _, raw in read_messages(reader, reader.connections)}
    reader.close()
    data = sample.skimage_data_dir()
    left = cv2.imread(str(data / "motorcycle_left.png"))[..., ::-1]
    np.testing.assert_array_equal(decode_image(messages["/stereo/left/image_rect"]), left)
    left_p = np.asarray(messages["/stereo/left/camera_info"].p).reshape(3, 4)
    right_p = np.asarray(messages["/stereo/right/camera_info"].p).reshape(3, 4)
    assert (left_p[0, 0], left_p[0, 2], left_p[1, 2]) == pytest.approx((994.978, 311.193,
                                                                        254.877), abs=1e-3)
    assert right_p[0, 2] - left_p[0, 2] == pytest.approx(31.086, abs=1e-3)  # doffs
    assert -right_p[0, 3] / right_p[0, 0] == pytest.approx(0.193001)
    gt = np.load(data / "motorcycle_disp.npz")["arr_0"]
    disparity = messages["/stereo/gt/disparity"]
    restored = published_disparity(disparity, "/stereo/disparity") + (left_p[0, 2] - right_p[0, 2])
    known = np.isfinite(gt)
    np.testing.assert_allclose(restored[known], gt[known], atol=1e-4)
    assert np.all(np.isnan(restored[~known]))
    assert disparity.f == pytest.approx(994.978) and disparity.t == pytest.approx(0.193001)
    assert messages["/stereo/gt/scene"].data == "middlebury2014/Motorcycle"
