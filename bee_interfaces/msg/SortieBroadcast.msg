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
float64 failure_rate            # lambda, rate at which a robot fails in any state, stops and never returns [1/s]; 0 = no failures (issue 12)
bool battery                    # energy-limited return on; the battery_* fields below apply only when true (issue 12)
float64 battery_capacity_mean   # mean energy of a robot at take-off, as seconds of flight [s]
float64 battery_capacity_sd     # standard deviation of that energy over robots [s]
float64 battery_capacity_min    # floor of a robot's energy at take-off [s]
float64 battery_drain_flying    # energy drained per second while flying [s/s]
float64 battery_drain_hovering  # energy drained per second while hovering [s/s]
float64 battery_return_speed    # speed of the straight flight home of a robot low on energy [m/s]
float64 battery_margin          # energy kept in reserve for the flight home [s]
float64 upload_period           # simulated time between two batched uploads of a shard [s]; 0 = one upload at the end (issue 12)
string signature               # HMAC-SHA256 (hex) over every other field but the header, keyed by the run's secret ("" = unsigned); docs/SECURITY.md
