# Per-cell flower-visit counts of one simulator shard for one sortie, uploaded by
# swarm_sim_node to hive_supervisor_node. Units: time s.
# Published reliable + keep-all: uploads must not be dropped.

std_msgs/Header header          # stamp: when the shard published the upload (ROS time)

string experiment_id            # echoes SortieBroadcast.experiment_id
uint32 sortie_index             # echoes SortieBroadcast.sortie_index (1-based)
uint32 shard_index              # k, 0-based index of the uploading shard (0 .. shard_count-1)
uint32 shard_count              # K, number of shards (echoed, for consistency checks)
uint32 robots_flown             # number of robots this shard simulated in this sortie
uint32 nx                       # number of grid cells along x (west -> east)
uint32 ny                       # number of grid cells along y (south -> north)
float64[] visits_per_cell       # visit counts; length nx*ny, row-major: index i = iy*nx + ix,
                                # cell 0 at the south-west corner [visits]
float64 simulated_time          # simulated time covered by this shard's sortie [s]
float64 wall_time               # wall-clock time the shard spent computing it [s]
uint32 robots_landed             # robots of this upload's share back at the hive so far (landed, not failed); at the final batch, every robot that returned
uint32 batch_index              # 0-based index of this batch of the shard's uploads in this sortie (0 when the shard uploads once)
bool final                      # true on the shard's last upload of this sortie (always true when it uploads once)
uint32 flown_by                 # the shard that actually flew this share (= shard_index normally; another live shard's index when the hive reassigned a lost shard's share, on_shard_loss reassign)
string signature               # HMAC-SHA256 (hex) over every other field but the header, keyed by the run's secret ("" = unsigned); docs/SECURITY.md
