# Progress of an experiment, published by hive_supervisor_node.

std_msgs/Header header          # stamp: when the status was published (ROS time)

string experiment_id            # identifies the run
string state                    # one of "planning" (sortie_index being planned), "waiting" (broadcast; uploads due), "done", "failed"
uint32 sortie_index             # j, 1-based index of the current sortie (0 before the first)
uint32 sortie_count             # beta, total number of sorties
float64 f1                      # objective f1 of the visits so far (see hive_supervisor.metrics)
float64 f2                      # objective f2 of the visits so far
float64 f3                      # objective f3 of the visits so far
string message                  # human-readable detail (e.g. which shard is missing)
