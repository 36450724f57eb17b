# Real-time mode only: one loop node's step k (the estimator in the loop, the controller) on
# /heli/timing/<node>, for the attribution of the plant's deadline misses (heli_common.step_timing). Times on
# the steady clock (CLOCK_MONOTONIC, shared by every process of the machine).
std_msgs/Header header        # stamp: simulated time t_k
uint64 step                   # sample index k
float64 received_s            # when the step began: its last input for step k was taken [s]
float64 published_s           # when the publish of its output for step k returned [s]
float64 compute_s             # the core's step: the estimator's update, the controller's control step [s]
float64 publish_s             # the output's publish call [s]
float64 gc_s                  # garbage-collection pause in the node's process since its step before [s]
uint32 gc_collections         # collections in that time
