# Simulated 'rig' for the adaptive-controller acceptance (scripts/adaptive_acceptance.py):
# the reference bench (config/bench.yaml) with every line's tubing -30 % (0.28 m instead of 0.40 m);
# the regulators are those of the file.
# Reference bench: the three-inlet flow-focusing rig of the paper
# "Dynamic modeling and predictive control of a microfluidic system".
# The paper gives the structure of the model but not its numbers; these are
# physically plausible values chosen to match what it does report:
# 1-3 uL/s flows below ~10 kPa, PI gains of ~5e+11 Pa/(m^3/s), MPC settling
# ~1.5-1.8 s, a 2nd-order regulator on line 2 and 3rd-order ones on 1 and 3.
# All pressures are gauge (relative to p_atm) unless a key says absolute.
# SI units throughout.
fluid:                    # 74 % water / 26 % glycerol by volume, 20 C
  density: 1066.0         # kg/m^3
  viscosity: 2.6e-3       # Pa s
  bulk_modulus: 2.5e+9     # Pa
air:
  gas_constant: 287.14    # J/(kg K)
  temperature: 293.15     # K
  gamma: 1.4
  p_atm: 101325.0         # Pa, absolute
  duct_area: 4.9e-6       # m^2 (2.5 mm ID air tubing)
lines:                    # reservoir -> flow meter -> chip inlet, circular
  - {radius: 2.5e-4, length: 0.28, flowmeter_volume: 1.0e-9, reservoir_air_volume: 1.0e-5}
  - {radius: 2.5e-4, length: 0.28, flowmeter_volume: 1.0e-9, reservoir_air_volume: 1.0e-5}
  - {radius: 2.5e-4, length: 0.28, flowmeter_volume: 1.0e-9, reservoir_air_volume: 1.0e-5}
chip:                     # rectangular channels, h <= w
  inlets:
    - {height: 1.0e-4, width: 2.0e-4, length: 5.0e-3}
    - {height: 1.0e-4, width: 1.0e-4, length: 5.0e-3}
    - {height: 1.0e-4, width: 2.0e-4, length: 5.0e-3}
  outlet: {height: 1.0e-4, width: 4.0e-4, length: 5.0e-3}
regulators:               # u = P + c1 P' + c2 P'' (+ c3 P''') , coefficients in s, s^2, s^3
  - [0.35, 0.035, 0.001]  # line 1: 3rd order
  - [0.25, 0.015]         # line 2: 2nd order
  - [0.35, 0.035, 0.001]  # line 3: 3rd order
flow_meter:
  noise_std: 1.0e-10      # m^3/s (0.1 uL/s; paper: +-0.3 uL/s at 3 sigma)
pressure_sensor:          # regulator pressure read-back (flow_rates.effort); optional, 0 if absent
  noise_std: 50.0         # Pa (0.5 mbar; an assumed value of the order of an MFCS read-back's jitter)
limits:
  pressure_max: 150000.0  # Pa gauge (glass reservoirs)
  pressure_min: 0.0       # Pa gauge
  pressure_rate_max: 100000.0  # Pa/s
# Tuning (sample time, horizon, alpha, Kalman beta and R, PI gains) is not part of the
# bench: it lives in the nodes' params files (config/mpc.yaml, kalman.yaml, pi.yaml).
