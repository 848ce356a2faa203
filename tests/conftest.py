"""System tests: the real nodes as separate processes over real DDS, a private domain each."""
import os

import pytest

# Localhost-only discovery for every participant this test process creates.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture
def domain_id():
    from cadenet_testing import private_domain_id

    return private_domain_id()


@pytest.fixture
def ros_env(domain_id):
    from cadenet_testing import ros_test_env

    return ros_test_env(domain_id)


@pytest.fixture
def listener(domain_id):
    from cadenet_testing import RosListener

    node = RosListener(domain_id)
    yield node
    node.close()
