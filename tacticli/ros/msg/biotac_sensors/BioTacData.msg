# One BioTac's reading in the SynTouch/Penn ROS driver (biotac_sensors): 12-bit ADC values.
string bt_serial
uint8 bt_position
time tdc_time
time tac_time
time pdc_time
time pac_time
time electrode_time
uint16 tdc_data
uint16 tac_data
uint16 pdc_data
uint16[] pac_data
uint16[] electrode_data
