# bag_player: replays a rosbag2 in real time (this setting has no ``ros2 bag play``).
# Every parameter the node declares, with its default. Generated from the node's declarations by
# tools/render_parameters.py: edit those, then rerun it. [run time]: may be changed on the running
# node (ros2 param set); every other parameter is read-only once the node runs.
/**/bag_player:  # any namespace (cadenet_launch --namespace)
  ros__parameters:
    bag: ""  # path of the rosbag2 folder to play (required)
    rate: 1.0  # playback speed factor (1.0 = real time) [0.001, 1000.0]
    loop: false  # restart from the beginning when the bag ends
    start_offset: 0.0  # seconds into the bag to start from [0.0, 1000000000.0]
    duration: 0.0  # s of bag time to play from the start offset (0 = to the end) [0.0, 1000000000.0]
    topics: [""]  # topics to play; [''] = all
    publish_clock: false  # publish /clock from the bag time (for use_sim_time)
    wait_for_subscribers: 1  # wait until the camera topic has this many subscribers (0 = no wait) [0, 100]
    wait_for_topics: [""]  # topics the graph's own nodes talk on (relative: in the player's namespace) that must have a publisher and a subscriber before the first frame, after the camera's subscribers (cadenet_launch: the safety detections, when the tracker runs): discovery under load can take seconds, and a frame played before it lost its tracks; [''] = none
    wait_timeout: 30.0  # s to wait for subscribers before playing anyway [0.0, 3600.0]
    start_delay: 0.5  # s to wait after subscribers appeared (discovery settling) [0.0, 60.0]
    exit_when_done: true  # shut down once the bag has been played
    relative_topics: true  # publish a bag topic /a/b as a/b, in the player's namespace (a bag recorded at the root replays into a namespaced graph; at the root nothing changes)
    pace_topics: [""]  # paced playback: before each camera frame, wait until every one of these topics (any message type with a header, e.g. cadenet/quality/detections) has published a message stamped at or after the previous frame, so slow nodes see every frame; [''] = play by the bag's clock alone
    pace_timeout: 10.0  # s to wait for the pace topics per frame, then play on (counted as a pace timeout) [0.0, 3600.0]
