"""The modelled system both halves share: the scenario (every modelling choice, with its range
and source), the air-to-ground channel and the sensor and UAV layouts."""
