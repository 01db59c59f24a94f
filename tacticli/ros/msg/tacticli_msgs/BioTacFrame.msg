# One 10 ms BioTac frame of a tacticli session (same fields as tacticli.BioTacFrame).
# header.stamp: host receive time; header.frame_id: the stream, e.g. biotac/F0.
std_msgs/Header header
string trial_id
uint64 device_time_us
uint32 finger
uint32[] electrodes
uint32 pdc
uint32 tac
uint32 tdc
uint32[] pac
