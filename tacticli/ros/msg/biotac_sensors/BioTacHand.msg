# Every BioTac of a hand at one instant (biotac_sensors driver, 100 Hz).
Header header
BioTacData[] bt_data
