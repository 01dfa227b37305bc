# perl-sumo experiment file. Every key, its unit and its default: docs/config.md.
# Unknown or misspelled keys are refused with a one-line error naming the key.

# The paper's experiments (Section III): I = 4 followers, T = 15 s, dt = 0.1 s, spacing 20 m,
# d in [15, 30] m (NOTES item 3). Unlisted keys take the defaults of docs/config.md.
scenarios:
  paper-s1:
    description: "Scenario 1: uniform motion at 15 m/s"
    duration_s: 15.0
    dt_s: 0.1
    followers: 4
    spacing_m: 20.0
    leader: {profile: constant, speed_mps: 15.0}
    sumo: {sumocfg: sumo_scenarios/straight/straight.sumocfg}   # used by --plant sumo

  paper-s2:
    description: "Scenario 2: 15 m/s for 2 s, -2 m/s^2 for 5.5 s, +2 m/s^2 for 5.5 s, constant 2 s"
    duration_s: 15.0
    dt_s: 0.1
    followers: 4
    spacing_m: 20.0
    leader:
      profile: phases
      speed_mps: 15.0
      phases: [[2.0, 0.0], [5.5, -2.0], [5.5, 2.0], [2.0, 0.0]]
    sumo: {sumocfg: sumo_scenarios/straight/straight.sumocfg}

  # Scenario 2 with a truck as follower 2: its own lag (the plant's and the
  # MPC's model of it), length and limits; every vehicle's limits on. Point-mass plant only.
  truck-s2:
    description: "Scenario 2 with follower 2 a truck: 12 m, tau 1.0 s, a_max 1.0, decel 3.5/6"
    duration_s: 15.0
    dt_s: 0.1
    followers: 4
    spacing_m: 20.0
    leader:
      profile: phases
      speed_mps: 15.0
      phases: [[2.0, 0.0], [5.5, -2.0], [5.5, 2.0], [2.0, 0.0]]
    vehicle_limits: {enabled: true}
    vehicles:
      - {follower: 2, tau_s: 1.0, mpc_tau_s: 1.0, length_m: 12.0,
         a_max_mps2: 1.0, decel_mps2: 3.5, emergency_decel_mps2: 6.0}

  # A motorway corridor in SUMO traffic: 3 lanes, on-ramp merge, off-ramp, speed-limit change,
  # cars and trucks. The leader drives freely under SUMO's car-following; the platoon is
  # inserted after 60 s of traffic on the rightmost lane, where ramp traffic merges and cuts in.
  corridor:
    description: "4 km motorway with background traffic; free leader; cut-ins from the on-ramp"
    duration_s: 100.0
    followers: 4
    spacing_m: 20.0
    leader: {profile: sumo, speed_mps: 33.33}   # the speed the SUMO baselines are matched at
    # physical followers: the cav vType's accel, decel and emergencyDecel bound the plant
    vehicle_limits: {enabled: true, a_max_mps2: 3.0, decel_mps2: 5.0, emergency_decel_mps2: 9.0}
    sumo:
      sumocfg: sumo_scenarios/corridor/corridor.sumocfg
      depart_s: 60.0
      depart_lane: 0
      kpi_edges: [main_0, main_accel, main_1, main_decel]   # SUMO edgeData: flow, speed, density
      kpi_sections: [main_1, main_decel]   # section flows [veh/h]: after the merge, before the exit

  # A signalised urban arterial in SUMO traffic: 2.6 km, 50 km/h, two lanes per direction, four
  # fixed-time lights (cycle 80 s) with side streets, cars and trucks. The free leader stops at
  # the red lights (stop-and-go down to 0 m/s); the platoon is inserted after 300 s of traffic on
  # the rightmost lane and its leader passes the fourth light about 225 s later.
  arterial:
    description: "2.6 km signalised arterial with side-street traffic; free leader; red lights"
    duration_s: 240.0
    followers: 4
    spacing_m: 20.0
    leader: {profile: sumo, speed_mps: 13.89}   # the speed the SUMO baselines are matched at
    # physical followers: the cav vType's accel, decel and emergencyDecel bound the plant
    vehicle_limits: {enabled: true, a_max_mps2: 3.0, decel_mps2: 5.0, emergency_decel_mps2: 9.0}
    sumo:
      sumocfg: sumo_scenarios/arterial/arterial.sumocfg
      depart_s: 300.0
      depart_lane: 0
      kpi_edges: [east_1, east_2, east_3]   # SUMO edgeData: flow, speed, density
      kpi_sections: [east_2, east_3]   # section flows [veh/h]

  # The two corridors under a time-gap spacing policy (desired spacing s0 + L + h v, here
  # 3 + 5 + 1.0 v m): the MPC's references and the SUMO baselines' vTypes (minGap 3 m) follow
  # it. The spacing bounds hold the policy at standstill (8 m) and at the corridor's speeds;
  # d_min_m stays above L + the cav vType's minGap (7.5 m), below which SUMO reports a collision.
  corridor-tg:
    description: "corridor with a time-gap policy (s0 3 m, h 1 s): 41.3 m at 33.3 m/s"
    duration_s: 100.0
    followers: 4
    spacing_m: 40.0   # the initial spacing
    spacing_policy: {kind: time_gap, s0_m: 3.0, time_gap_s: 1.0}
    mpc: {limits: {d_min_m: 7.6, d_max_m: 60.0}}
    leader: {profile: sumo, speed_mps: 33.33}
    # physical followers: the cav vType's accel, decel and emergencyDecel bound the plant
    vehicle_limits: {enabled: true, a_max_mps2: 3.0, decel_mps2: 5.0, emergency_decel_mps2: 9.0}
    sumo:
      sumocfg: sumo_scenarios/corridor/corridor.sumocfg
      depart_s: 60.0
      depart_lane: 0
      kpi_edges: [main_0, main_accel, main_1, main_decel]   # SUMO edgeData: flow, speed, density
      kpi_sections: [main_1, main_decel]   # section flows [veh/h]: after the merge, before the exit

  arterial-tg:
    description: "arterial with a time-gap policy (s0 3 m, h 1 s): 21.9 m at 13.9 m/s, 8 m stopped"
    duration_s: 240.0
    followers: 4
    spacing_m: 20.0   # the initial spacing
    spacing_policy: {kind: time_gap, s0_m: 3.0, time_gap_s: 1.0}
    mpc: {limits: {d_min_m: 7.6, d_max_m: 30.0}}
    leader: {profile: sumo, speed_mps: 13.89}
    # physical followers: the cav vType's accel, decel and emergencyDecel bound the plant
    vehicle_limits: {enabled: true, a_max_mps2: 3.0, decel_mps2: 5.0, emergency_decel_mps2: 9.0}
    sumo:
      sumocfg: sumo_scenarios/arterial/arterial.sumocfg
      depart_s: 300.0
      depart_lane: 0
      kpi_edges: [east_1, east_2, east_3]   # SUMO edgeData: flow, speed, density
      kpi_sections: [east_2, east_3]   # section flows [veh/h]

  # CAV traffic (sumo.cavs): a share of the background demand are CAVs that form platoons, each
  # platoon under its own MPC and every CAV's own residual learner; SUMO runs from its begin for
  # depart_s + duration_s, every vehicle's FCD is written (the report's time-space diagram).
  # The penetration experiment sweeps the share and the demand (sumo.demand_scale).
  corridor-cavs:
    description: "corridor: the background demand's CAVs platoon (share swept)"
    duration_s: 100.0
    followers: 4
    spacing_m: 20.0
    leader: {profile: sumo, speed_mps: 33.33}   # the speed the SUMO baselines are matched at
    sumo:
      sumocfg: sumo_scenarios/corridor/corridor.sumocfg
      depart_s: 60.0
      fcd: all
      fcd_gzip: true
      kpi_edges: [main_0, main_accel, main_1, main_decel]
      cavs: {share: 0.0}

  arterial-cavs:
    description: "arterial: the background demand's CAVs platoon (share swept)"
    duration_s: 240.0
    followers: 4
    spacing_m: 20.0
    leader: {profile: sumo, speed_mps: 13.89}
    sumo:
      sumocfg: sumo_scenarios/arterial/arterial.sumocfg
      depart_s: 300.0
      fcd: all
      fcd_gzip: true
      kpi_edges: [east_1, east_2, east_3]
      cavs: {share: 0.0}

  # Beyond the paper: a sinusoidal leader, and an MPC whose model lag is mis-calibrated
  # (plant tau 0.7 s, MPC tau 0.5 s).
  sinusoid:
    description: "Leader speed 15 +- 3 m/s with a 10 s period"
    duration_s: 30.0
    leader: {profile: sinusoid, speed_mps: 15.0, amplitude_mps: 3.0, period_s: 10.0}

  miscalibrated-s2:
    description: "Scenario 2 with the plant's lag 0.7 s while the MPC assumes 0.5 s"
    duration_s: 15.0
    vehicle: {tau_s: 0.7}
    leader:
      profile: phases
      speed_mps: 15.0
      phases: [[2.0, 0.0], [5.5, -2.0], [5.5, 2.0], [2.0, 0.0]]

  # A realistic loop (results/README.md#a-realistic-control-loop): vehicle limits on
  # (a_max 2.6, comfortable 4.5, emergency 9 m/s^2) and 5 m vehicles (a collision is a gap <= 0).
  # The robustness sweep is Scenario 2 with sensing noise (n1) x 0.1 s delay on both links (d1)
  # x 10% bursty loss on both links (l1: Gilbert-Elliott, mean burst 1 / 0.18 = 5.6 steps).
  robust-n0-d0-l0: &robust
    description: "Scenario 2 with vehicle limits: ideal sensing and links"
    duration_s: 15.0
    leader:
      profile: phases
      speed_mps: 15.0
      phases: [[2.0, 0.0], [5.5, -2.0], [5.5, 2.0], [2.0, 0.0]]
    vehicle_length_m: 5.0
    vehicle_limits: {enabled: true}

  robust-n1-d0-l0: &noisy
    <<: *robust
    description: "Scenario 2 with vehicle limits: sensing noise"
    sensing: {position_std_m: 0.1, speed_std_mps: 0.1, accel_std_mps2: 0.2}

  robust-n0-d1-l0:
    <<: *robust
    description: "Scenario 2 with vehicle limits: 0.1 s delay"
    comms: &delay {uplink: {delay_s: 0.1}, downlink: {delay_s: 0.1}}

  robust-n1-d1-l0:
    <<: *noisy
    description: "Scenario 2 with vehicle limits: sensing noise, 0.1 s delay"
    comms: *delay

  robust-n0-d0-l1:
    <<: *robust
    description: "Scenario 2 with vehicle limits: 10% bursty loss"
    comms: &loss
      uplink: {burst: &burst {p_good_to_bad: 0.02, p_bad_to_good: 0.18}}
      downlink: {burst: *burst}

  robust-n1-d0-l1:
    <<: *noisy
    description: "Scenario 2 with vehicle limits: sensing noise, 10% bursty loss"
    comms: *loss

  robust-n0-d1-l1:
    <<: *robust
    description: "Scenario 2 with vehicle limits: 0.1 s delay, 10% bursty loss"
    comms: &delay-loss
      uplink: {delay_s: 0.1, burst: *burst}
      downlink: {delay_s: 0.1, burst: *burst}

  robust-n1-d1-l1:
    <<: *noisy
    description: "Scenario 2 with vehicle limits: sensing noise, 0.1 s delay, 10% bursty loss"
    comms: *delay-loss

  # 30 s of a sinusoidal leader (15 +- 3 m/s, period 10 s) for the errors that change.
  sinusoid-limits:
    description: "Leader speed 15 +- 3 m/s with a 10 s period, vehicle limits on"
    duration_s: 30.0
    leader: {profile: sinusoid, speed_mps: 15.0, amplitude_mps: 3.0, period_s: 10.0}
    vehicle_length_m: 5.0
    vehicle_limits: {enabled: true}

  # The leader brakes at -4 m/s^2 from 20 to 4 m/s, waits, and speeds up again.
  hard-braking:
    description: "Leader at 20 m/s brakes at -4 m/s^2 for 4 s, vehicle limits on"
    duration_s: 15.0
    leader:
      profile: phases
      speed_mps: 20.0
      phases: [[3.0, 0.0], [4.0, -4.0], [4.0, 0.0], [4.0, 1.5]]
    vehicle_length_m: 5.0
    vehicle_limits: {enabled: true}

# Built-in errors: none, affine (0.1 + 1.1 u), quadratic (0.1 + u + 0.01 u^2), both with noise
# std 0.3 m/s. More can be defined here:
errors:
  affine-strong: {c0: 0.3, c1: 1.2, c2: 0.0, noise_std_mps: 0.3}
  # The affine error until 10 s, then an actuator that gives 20% less (0.1 + 0.9 u).
  step-change: {c0: 0.1, c1: 1.1, noise_std_mps: 0.3, schedule: [[10.0, 0.1, 0.9, 0.0, 0.3]]}
  # The affine error whose gain drifts down by 0.01 per second from 5 s (1.1 -> 0.85 at 30 s).
  drift: {c0: 0.1, c1: 1.1, noise_std_mps: 0.3, drift_per_s: [0.0, -0.01, 0.0], drift_start_s: 5.0}

# Batches: `perl-sumo batch scenarios.yaml --experiment NAME --jobs 2`.
experiments:
  # PERL against SUMO's built-in car-following on both corridors, under both spacing policies
  # (results/compare/): 4 scenarios x 7 controllers x 3 errors x 5 seeds = 420 runs, plus the
  # no-platoon reference run of each scenario and seed (SUMO's default model drives the platoon).
  compare:
    scenarios: [corridor, corridor-tg, arterial, arterial-tg]
    reference_run: true
    # sumo:<model> runs through the injected error and lag (sumo:<model>:native: SUMO's as it is).
    controllers: [mpc, mpc+q, mpc+nn, sumo:krauss, sumo:idm, sumo:acc, sumo:cacc]
    errors: [none, affine, quadratic]   # the paper's two errors, and none as a reference
    seeds: [0, 1, 2, 3, 4]

  # The worked study of examples/corridor_study.py (perl-sumo batch scenarios.yaml --experiment
  # corridor-study --set duration_s=60 --set sumo.fcd=all --out results/corridor_study).
  corridor-study:
    scenarios: [corridor]
    reference_run: true
    controllers: [mpc+q, sumo:idm]
    errors: [affine]
    seeds: [0, 1]

  corridor-perl:
    scenarios: [corridor]
    controllers: [mpc, mpc+q, mpc+nn]
    errors: [none, affine, quadratic]
    seeds: [0, 1, 2, 3, 4]

  tau-sweep:
    scenarios: [paper-s2]
    controllers: [mpc, mpc+q, mpc+nn]
    errors: [affine]
    seeds: [0, 1, 2]
    sweep: [["vehicle.tau_s", [0.5, 0.7]]]
    plant: pointmass

  # A heterogeneous platoon: a truck as follower 2.
  truck:
    scenarios: [truck-s2]
    controllers: [mpc, mpc+nn, mpc+q, mpc+oracle]
    errors: [quadratic]
    seeds: [0, 1, 2, 3, 4]
    plant: pointmass

  # A realistic loop, point-mass plant, vehicle limits on; results/README.md.
  robustness:
    scenarios: [robust-n0-d0-l0, robust-n1-d0-l0, robust-n0-d1-l0, robust-n1-d1-l0,
                robust-n0-d0-l1, robust-n1-d0-l1, robust-n0-d1-l1, robust-n1-d1-l1]
    controllers: [mpc, mpc+nn, mpc+q, mpc+oracle]
    errors: [affine]
    seeds: [0, 1, 2, 3, 4]
    plant: pointmass

  error-change:
    scenarios: [sinusoid-limits]
    controllers: [mpc, mpc+nn, mpc+q, mpc+oracle]
    errors: [step-change, drift]
    seeds: [0, 1, 2, 3, 4]
    plant: pointmass

  hard-braking:
    scenarios: [hard-braking]
    controllers: [mpc, mpc+nn, mpc+q, mpc+oracle]
    errors: [quadratic]
    seeds: [0, 1, 2, 3, 4]
    plant: pointmass

  # Platooning at a penetration rate (results/penetration/): CAV share 0..1 x two demand levels
  # (SUMO's --scale) x seeds on both corridors; share 0 is the reference run (no CAV: SUMO
  # alone), run once per demand and seed. The baselines drive the same CAVs with SUMO's CACC or
  # ACC, per vehicle, without a platoon manager and without the injected error.
  penetration:
    scenarios: [corridor-cavs, arterial-cavs]
    controllers: [mpc, mpc+q, sumo:cacc, sumo:acc, simpla]
    errors: [affine]
    seeds: [0, 1, 2, 3, 4]
    sweep: [["sumo.demand_scale", [0.7, 1.0]],
            ["sumo.cavs.share", [0.0, 0.1, 0.25, 0.5, 0.75, 1.0]]]

# Table 1: `perl-sumo paper --out DIR`.
paper:
  scenarios: [paper-s1, paper-s2]
  errors: [affine, quadratic]
  controllers: [mpc, mpc+nn, mpc+q, mpc+oracle]
