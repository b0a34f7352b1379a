import pytest

from labelgen.errors import ConfigError
from labelgen.ops.keypoint_config import KeypointConfig
from labelgen.structured import build


def test_bad_settings_raise_typed_errors():
    with pytest.raises(ConfigError):
        KeypointConfig(num_homographies=0)
    with pytest.raises(ConfigError, match="valid keys"):
        build(KeypointConfig, {"radius": 3}, "keypoints")
