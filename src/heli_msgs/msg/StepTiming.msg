# Real-time mode only: how the plant kept its wall-clock schedule at the step it advanced from.
std_msgs/Header header        # stamp: simulated time t_k of the step advanced from
uint64 step                   # sample index k (the plant moves k -> k+1)
float64 lateness_s            # wall time after the scheduled instant t0 + (k+1)·Ts at which it advanced [s]
uint64 command_step           # step of the command applied over [t_k, t_{k+1}) (the latest valid one; 0 if none yet)
bool deadline_missed          # true if Command(k) had not arrived: the last command was held, as on a rig
# Where the time went, for the attribution of each miss (heli_common.step_timing). Appended after the fields
# above: those keep their offsets, and bags recorded before these existed read as before. Times on the steady
# clock (CLOCK_MONOTONIC, shared by every process of the machine).
float64 tick_s                # when the tick that advanced this step began [s] (its due instant: tick_s - lateness_s)
float64 sample_published_s    # when publishing sample k (measurement, truth, clock) ended [s]
float64 publish_s             # how long publishing sample k took [s]
float64 gc_s                  # garbage-collection pause in the plant's process since the step before advanced [s]
uint32 gc_collections         # collections in that time
