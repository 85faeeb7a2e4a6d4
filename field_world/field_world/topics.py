"""The ROS 2 graph's names and QoS, defined once for every node (the contract between them).

Everything is reliable (see docs/ROS.md for the reasons):

* ``LATCHED_QOS`` -- keep-last 1, transient-local: the field layout, its occupancy grid, the
  sortie broadcast (a late shard still gets the current sortie), the hive's status and its
  cumulative visit map (``hive/visit_map``, refreshed after every sortie);
* ``DIAGNOSTICS_QOS`` -- ``/diagnostics`` from every node (keep-last 10, volatile);
* ``POSES_QOS`` -- a shard's robot-position snapshots ``~/poses`` (keep-last 1, volatile);
* ``UPLOAD_QOS`` -- keep-all, transient-local: uploads are never dropped, and an upload
  published before the hive's reader matched still arrives;
* ``ASSIGNMENT_QOS`` -- ``hive/assignment`` (a lost shard's share handed to a live shard,
  ``on_shard_loss`` reassign): keep-all, transient-local like the uploads, so no assignment is
  lost or pushed out, and a shard that (re)starts late still sees the current sortie's;
* ``HEARTBEAT_QOS`` -- ``swarm/heartbeat`` (keep-last 10, volatile): a shard's "still alive";
* ``BROADCAST_READER_QOS`` -- a shard's reader of ``hive/sortie``: transient-local like the
  writer, but keep-all, so that a burst of foreign or rejected broadcasts can never push the
  real one out of the reader's queue before the shard has looked at it (docs/SECURITY.md).
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LAYOUT_SERVICE = "field/get_layout"
LAYOUT_TOPIC = "field/layout"
OCCUPANCY_TOPIC = "field/occupancy"
SORTIE_TOPIC = "hive/sortie"
UPLOAD_TOPIC = "swarm/upload"
HEARTBEAT_TOPIC = "swarm/heartbeat"
ASSIGNMENT_TOPIC = "hive/assignment"
STATUS_TOPIC = "hive/status"
VISIT_MAP_TOPIC = "hive/visit_map"
DIAGNOSTICS_TOPIC = "/diagnostics"
POSES_TOPIC = "~/poses"       # a shard's live view: /swarm_sim_<k>/poses

LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
UPLOAD_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
BROADCAST_QOS = LATCHED_QOS
BROADCAST_READER_QOS = UPLOAD_QOS
ASSIGNMENT_QOS = UPLOAD_QOS
#: ``swarm/heartbeat``: only the latest beat of each shard matters (reliable, volatile, keep-last 10)
HEARTBEAT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
STATUS_QOS = LATCHED_QOS
VISIT_MAP_QOS = LATCHED_QOS
#: ``/diagnostics``: as diagnostic_updater publishes it (reliable, volatile, keep-last 10)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
#: a shard's live view (``~/poses``): reliable, volatile, keep-last 1 -- only the newest snapshot matters
POSES_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
