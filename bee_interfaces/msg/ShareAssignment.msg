# The hive hands a lost shard's share of one sortie to a live shard (on_shard_loss reassign),
# published on hive/assignment (reliable, transient-local, keep-all). The assigned shard flies
# share `share_index` with that share's own random stream (seed, sortie_index, share_index)
# and uploads it with shard_index = share_index, flown_by = assigned_to.
std_msgs/Header header          # stamp: when the hive published it (ROS time)
string experiment_id            # the experiment (echoes SortieBroadcast.experiment_id)
uint32 sortie_index             # the sortie whose share is reassigned (1-based)
uint32 share_index              # the lost shard's index: the share to fly (0 .. shard_count-1)
uint32 assigned_to              # the live shard that flies it (0 .. shard_count-1)
uint32 shard_count              # K (for consistency checks)
string signature                # HMAC-SHA256 (hex) over every other field but the header ("" = unsigned); docs/SECURITY.md
