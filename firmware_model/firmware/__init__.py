"""The SH7145F firmware: estimator, Davison servo (Eqs. 9-16), modes, parameters and MAVLink endpoint."""
