# Parameters of one sortie, broadcast by the hive (hive_supervisor_node) to every
# swarm simulator shard (swarm_sim_node). Units (REP 103): length m, time s.
# Published reliable + transient-local so a late-joining shard still gets it.

std_msgs/Header header          # stamp: when the hive issued this broadcast (ROS time); frame_id: the field frame ("field")
string experiment_id            # identifies the run; uploads must echo it
uint32 sortie_index             # j, 1-based index of this sortie (1 .. sortie_count)
uint32 sortie_count             # beta, total number of sorties in the experiment
uint32 robot_count              # N, total number of robots over all shards
uint32 shard_count              # K, number of simulator shards sharing the N robots
float64 sortie_duration         # t_s, duration of one sortie [s]
float64 time_step               # dt, integration time step of the micro model [s]
float64 k_fly                   # k_fly, rate of switching hover -> fly [1/s]
float64 speed                   # v, flight speed of a robot [m/s]
float64 diffusion               # D, diffusion coefficient of the random walk [m^2/s]
float64[] hover_rate_per_row    # k_hov, rate of switching fly -> hover over row q [1/s]; length Q (row_count)
float64 beacon_x                # x of the beacon the velocity field points to [m]
float64 beacon_y                # y of the beacon the velocity field points to [m]
uint32 switch_row               # r_v, 1-based row at which the velocity field switches direction
uint64 seed                     # base RNG seed; shard k derives its own stream from (seed, sortie_index, k)
string signature               # HMAC-SHA256 (hex) over every other field but the header, keyed by the run's secret ("" = unsigned); docs/SECURITY.md
