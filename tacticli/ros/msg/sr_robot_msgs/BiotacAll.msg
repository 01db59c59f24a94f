# The five fingertips of a Shadow hand (ff, mf, rf, lf, th).
Header header
Biotac[5] tactiles
