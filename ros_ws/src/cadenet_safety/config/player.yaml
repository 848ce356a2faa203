# bag_player: replays a rosbag2 in real time (stands in for `ros2 bag play`).
bag_player:
  ros__parameters:
    bag: ""                         # rosbag2 folder (required; the launcher's --bag sets it)
    rate: 1.0                       # playback speed factor
    loop: false                     # restart at the end
    start_offset: 0.0               # s into the bag
    duration: 0.0                   # s of bag time to play (0 = to the end)
    topics: [""]                    # topics to play; [""] = all
    publish_clock: false            # publish /clock (for use_sim_time)
    wait_for_subscribers: 1         # wait for this many camera subscribers (0 = no wait)
    wait_timeout: 30.0              # s, then play anyway
    start_delay: 0.5                # s after the subscribers appeared
    exit_when_done: true            # shut down when the bag has been played
