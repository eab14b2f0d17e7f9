# State of a recorder_node's bag, on its private topic ~/status (/recorder/status under the
# default name; reliable, transient_local, depth 1). Published when the recorded message counts
# have changed (at most every status_period), and once more when the bag is finished. The recorder
# does not record this topic. Lets a user or a supervising program (the demo) see that the
# messages it cares about are in the bag before it stops their publishers.

# Time of the status; frame_id is empty.
std_msgs/Header header
# The bag directory being written (absolute path).
string bag
# True once the bag is finished (MCAP summary and metadata.yaml written): nothing more is recorded.
bool finished
# Recorded topics (fully qualified names) and, in the same order, the number of messages of each
# written to the bag so far.
string[] topics
uint64[] message_counts
# Messages written so far, all topics.
uint64 message_count
