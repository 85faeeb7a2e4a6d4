# A swarm_sim shard says it is alive (published every heartbeat_period s on swarm/heartbeat).
# The hive notices a shard that stops beating (killed, crashed, cut off) within its
# shard_loss_timeout instead of the whole sortie_timeout.
std_msgs/Header header          # stamp: when the shard sent it (ROS time)
string experiment_id            # the experiment the shard follows ("" before its first broadcast)
uint32 shard_index              # k, 0-based
uint32 shard_count              # K
uint32 sortie_index             # the last sortie it accepted (0 = none yet)
bool busy                       # true while it is flying a sortie
string signature                # HMAC-SHA256 (hex) over every other field but the header ("" = unsigned); docs/SECURITY.md
