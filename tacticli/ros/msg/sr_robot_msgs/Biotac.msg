# One BioTac on a Shadow hand: two PAC samples per message; 19 electrodes (24 on a BioTac SP).
int16 pac0
int16 pac1
int16 pdc
int16 tac
int16 tdc
int16[] electrodes
