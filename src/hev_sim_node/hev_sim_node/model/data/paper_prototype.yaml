# "paper prototype": the vehicle of the paper (shared/paper, Table 1) completed with public
# Prius-class data for what the paper leaves out. Every value names its source.
# Units are SI unless the key says otherwise (rpm, Ah, g/kJ, g/L).
# Copy this file to describe your own vehicle: every key is required, unknown keys are errors.
schema_version: 1
name: paper prototype
# fitted component coefficients written by `fit_component_maps` (relative to this file)
fits_file: component_fits.json

vehicle:
  mass_kg: 1733.5                # Table 1
  tire_radius_m: 0.305           # Table 1
  frontal_area_m2: 2.16          # Table 1
  drag_coefficient: 0.306        # FASTSim 2016 Toyota Prius Two, drag_coef fitted to EPA coast-down
  rolling_resistance_coefficient: 0.0064  # FASTSim 2016 Toyota Prius Two, wheel_rr_coef (EPA A,B,C)
  air_density_kg_m3: 1.2         # ISO 2533 standard atmosphere near 20 C (1.204), rounded
  gravity_m_s2: 9.81             # standard gravity 9.80665, rounded
  road_slope_rad: 0.0            # flat road: the paper gives no slope for its routes

driveline:
  inertia_engine_kg_m2: 0.141    # Table 1 (printed "km m^2": read kg m^2, model-notes)
  inertia_generator_kg_m2: 0.074 # Table 1
  inertia_motor_kg_m2: 0.0154    # Table 1
  inertia_ring1_kg_m2: 1.0e-10   # Table 1
  inertia_ring2_kg_m2: 1.0e-10   # Table 1
  inertia_differential_kg_m2: 1.0e-10  # Table 1
  eps1: 2.6                      # Table 1 (Prius PG: 78 ring / 30 sun teeth)
  eps2: 3.8                      # Table 1
  g_r: 0.43                      # Table 1
  g_f: 3.95                      # Table 1
  # eq. (20) is identified in the paper but not printed. Project assumption: 0.97, a typical
  # efficiency of a two-mesh spur/planetary reduction (ADVISOR TX_* files use 0.95-0.98).
  efficiency_b_eta: 0.97
  # A_eta(v) = -0.1 Nm/(m/s) * v at the propeller shaft: a small viscous spin loss (project
  # assumption, about 40 N at the wheels at 30 m/s); zero at standstill so it never pushes back.
  spin_loss_nm_per_m_s: 0.1

engine:
  max_torque_nm: 150             # paper section 4.2: Omega_tau_e = [0 : 150] Nm
  max_speed_rpm: 5500            # paper section 4.2: Omega_omega_e = [0 : 5500] rpm
  idle_speed_rpm: 1000           # Toyota 1NZ-FXE warm idle, about 1000 rpm
  # ADVISOR-style scaling of the 1NZ-FXE map (43 kW, 102 Nm, 4000 rpm; ADVISOR FC_PRIUS_JPN)
  # to the prototype: 150 / 101.971 Nm and 5500 / 4000 rpm. Fuel scales with their product.
  map_torque_scale: 1.471
  map_speed_scale: 1.375
  # Engine drag when it turns unfuelled (fuel cut, or below idle while MG1 spins it):
  # tau_f = fmep V_d / (4 pi) with the Barnes-Moss fit of total friction mean effective
  # pressure for four-stroke spark-ignition engines of 0.845-2.0 L quoted in J. B. Heywood,
  # Internal Combustion Engine Fundamentals (McGraw-Hill 1988), ch. 13:
  # fmep = 0.97 + 0.15 (N/1000) + 0.05 (N/1000)^2 bar, N in rpm (17 Nm at 1000 rpm here).
  displacement_l: 1.8            # later-Prius 1.8 L 2ZR-FXE (142 Nm), the production engine closest to 150 Nm
  fmep_c0_bar: 0.97
  fmep_c1_bar: 0.15
  fmep_c2_bar: 0.05
  # Fuel of one start beyond the running fuel. Project assumption: 1 s of warm idle fuel of
  # this map (0.21 g/s at 1000 rpm), the order of the per-start fuel-equivalent penalties
  # used in DP studies with engine start costs (e.g. T. Nuesch et al., Energies 7(2):834-856,
  # 2014, which charges every start a constant fuel penalty). Set 0 to leave it out.
  start_fuel_g: 0.2

generator:                       # MG1
  max_torque_nm: 85              # 55 Nm (ADVISOR GC_PRIUS_JPN) x map_torque_scale, rounded
  max_power_w: 42000             # later-Prius MG1 42 kW (shared/data README)
  max_speed_rpm: 10000           # Prius (2nd/3rd generation) MG1 limit, 10000 rpm
  map_torque_scale: 1.54         # 42 kW / 15 kW = 2.8 = torque x speed scale
  map_speed_scale: 1.818         # 10000 / 5500 rpm (the map's highest speed)

motor:                           # MG2
  max_torque_nm: 207             # later-Prius MG2 207 Nm (shared/data README)
  max_power_w: 60000             # later-Prius MG2 60 kW (shared/data README)
  max_speed_rpm: 13500           # Prius (3rd generation) MG2 limit, about 13500 rpm
  map_torque_scale: 0.679        # 207 / 305 Nm (ADVISOR MC_PRIUS_JPN peak torque)
  map_speed_scale: 2.946         # (60 kW / 30 kW) / 0.679: keeps 60 kW at the 207 Nm base point

battery:
  model: constant                # 'constant' U_o, R_b (the paper's eq. 34-37) or 'soc_table'
  open_circuit_voltage_v: 201.6  # Prius NiMH pack, 28 modules x 7.2 V (shared/data README)
  # 28 x mean of charge/discharge module resistance at SoC 0.6 (ADVISOR ESS_NIMH6: 0.0269 and
  # 0.0198 ohm per module)
  internal_resistance_ohm: 0.654
  capacity_ah: 6.5               # Prius NiMH pack, 6.5 Ah (shared/data README)
  soc_min: 0.01                  # paper section 4.2: x in [0.01 : 0.99]
  soc_max: 0.99                  # paper section 4.2
  # project choice: 12 kW, 77 % of U_o^2/(4 R_b) = 15.5 kW, the most this pack can deliver
  max_discharge_power_w: 12000
  max_charge_power_w: 12000
  # only for model 'soc_table': per-module OCV and charge/discharge resistance vs SoC
  # (e.g. ../shared/data/components/battery_nimh6_module_ocv_r.csv), times modules_in_series
  soc_table_file: ''
  modules_in_series: 28

cost:
  gamma_e_g_per_kj: 0.0129       # paper section 4.2: Gamma_e = 0.0129, read as g per kJ (model-notes)
  fuel_density_g_per_l: 745      # gasoline, EN 228 range 720-775 g/L; model-notes "about 745"
