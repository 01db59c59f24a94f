# Probe or joint displacement of a tacticli session (same fields as tacticli.Displacement).
# values are in `unit` (mm, m or rad); effort is optional (empty when not recorded).
std_msgs/Header header
string trial_id
uint64 device_time_us
float64[] values
string unit
float64[] effort
