"""``python -m wave_stereo_ros.train``: the training command under its short name."""

import sys

from wave_stereo_ros.training.train import main

if __name__ == "__main__":
    sys.exit(main())
