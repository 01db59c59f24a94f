# One 50 Hz CySkin frame of a tacticli session (same fields as tacticli.CySkinFrame).
# header.stamp: host receive time; header.frame_id: the stream, e.g. cyskin/0.
std_msgs/Header header
string trial_id
uint64 device_time_us
uint32 module
int32[] taxels
