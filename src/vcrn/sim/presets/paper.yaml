# The paper's virtual experiment (section 4.2, Figure 9a). A survey run over the SPS cluster whose
# first 20-30 s (a straight leg over plain seafloor just north of the protection structure) form
# the type-1 reference points, and two working (inspection) runs: `near` starts 1-2 m and
# 15-30 deg of heading from the survey start (paper 3.4.1), `far` starts out of sight of it
# (3.4.2). Each working run first flies a long leg of its own (>= 22 m), then crosses the
# survey's initial segment northwards, turns, crosses it again southwards and passes straight
# over the manifold, high enough to hold it fully in view for recognition, as the paper's trajectory 2 (PR1 references at positions 45 and
# 57, the object reference at 51). Waypoints are relative to the objects' footprint centres, so
# the runs follow the cluster layout; tests/test_sim_paper_preset.py checks these properties.
version: 1
seed: 0
water: coastal
camera: {width: 1200, height: 900, hfov_deg: 70.0, baseline: 0.25, fps: 10.0, pitch_deg: 0.0}
runs:
  - name: survey
    speed_mps: 0.5
    altitude_m: 3.6
    object_clearance_m: [2.9, 2.9, 3.4, 2.9, 2.9, 2.9]   # higher over the long manifold
    start_time_s: 0.0
    waypoints:
      - {object: protection, offset: [-12.0, 3.5]}
      - {object: protection, offset: [3.0, 3.5]}
      - {object: manifold, offset: [-3.0, 0.0], frame: object}
      - {object: manifold, offset: [3.5, 0.0], frame: object}
      - {object: wellhead, offset: [0.0, 0.0]}
      - {object: spool, offset: [0.0, 0.0]}
  - name: near
    speed_mps: 0.5
    altitude_m: 3.8
    object_clearance_m: [2.9, 2.9, 2.9, 2.9, 2.9, 3.4, 3.4]   # higher over the manifold: in view
    start_time_s: 600.0
    waypoints:
      - {object: protection, offset: [-12.6, 2.2]}
      - {object: protection, offset: [-10.33, 1.14]}
      - {object: protection, offset: [-11.2, -8.0]}
      - {object: protection, offset: [-7.5, -8.5]}
      - {object: protection, offset: [-7.5, 7.5]}
      - {object: manifold, offset: [-3.5, 0.0], frame: object}
      - {object: manifold, offset: [2.2, 0.0], frame: object}
  - name: far
    speed_mps: 0.5
    altitude_m: 4.0
    object_clearance_m: [2.9, 2.9, 2.9, 3.4, 3.4]
    start_time_s: 1200.0
    waypoints:
      - {object: protection, offset: [2.0, -19.0]}
      - {object: protection, offset: [-7.5, -7.0]}
      - {object: protection, offset: [-7.5, 7.5]}
      - {object: manifold, offset: [-3.5, 0.0], frame: object}
      - {object: manifold, offset: [2.2, 0.0], frame: object}
