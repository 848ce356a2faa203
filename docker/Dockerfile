# CADENet for ROS 2 on a full ROS 2 Jazzy (Ubuntu 24.04, Python 3.12).
#
#   docker build -f docker/Dockerfile -t cadenet .
#   docker run --rm -it --ipc=host -v /path/to/shared:/shared:ro cadenet make demo
#   docker run --rm -it --ipc=host --net=host cadenet \
#       bash -lc 'ros2 launch cadenet_bringup cadenet.launch.py camera_topic:=/my/camera/image_raw'
#
# --ipc=host (or --shm-size=1g): the graph moves megabyte camera frames through Fast DDS shared
# memory; Docker's default 64 MB /dev/shm is too small. The data and weights are not in the image:
# mount a folder laid out like ../shared (dawn/, models/) at /shared, or give paths as parameters.
FROM ros:jazzy-ros-base

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-venv python3-pip python3-colcon-common-extensions make git \
        ros-jazzy-diagnostic-msgs ros-jazzy-sensor-msgs ros-jazzy-rosbag2-storage-mcap \
        ros-jazzy-ament-flake8 ros-jazzy-ament-pep257 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/cadenet
COPY . /opt/cadenet
ENV ROS_DISTRO=jazzy CADENET_SHARED=/shared DAWN=/shared/dawn
# With ROS_DISTRO=jazzy and rclpy importable, `make setup` builds against /opt/ros/jazzy and installs
# only the non-ROS Python dependencies (into a venv that sees the system packages).
RUN bash -c 'source /opt/ros/jazzy/setup.bash && make setup'

RUN printf '%s\n' 'source /opt/ros/jazzy/setup.bash' 'source /opt/cadenet/setup.sh' >> /root/.bashrc
SHELL ["/bin/bash", "-lc"]
ENTRYPOINT ["/bin/bash", "-c", "source /opt/ros/jazzy/setup.bash && source /opt/cadenet/setup.sh && exec \"$@\"", "--"]
CMD ["cadenet_launch"]
