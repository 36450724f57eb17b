# A plant's safety action (docs/plant.md#stale-command-and-e-stop): its command watchdog or an e-stop made it
# apply zero PWM, held until the run stops. Published once, on /heli/safety, by the plant (heli-sil's or yours).
std_msgs/Header header        # stamp: t_k, the sample time from which zero PWM is applied
uint64 step                   # k: zero PWM applied over [t_k, t_{k+1}) and held
string kind                   # 'watchdog' (no valid command within watchdog_s) or 'estop' (/heli/estop)
int64 last_command_step       # step of the newest valid command received (-1: none)
float64 command_age_s         # wall time from the newest valid command's arrival to the action [s]
float64 watchdog_s            # the watchdog's bound [s]
string reason                 # one line: what happened (the e-stop's sender and text, or the watchdog's bound)
string source                 # the plant node that acted (e.g. 'plant', 'rig_emulator')
