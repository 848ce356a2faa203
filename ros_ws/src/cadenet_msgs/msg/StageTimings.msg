# Wall-clock time of each processing stage of one frame in one node.

std_msgs/Header header       # stamp of the source frame
string node                  # node name
string[] stages              # stage names, in execution order
float64[] durations          # s, same order as stages
float64 total                # s, whole frame
