name: decar_qube_rig
params:
  B_theta:
    dist: uniform
    low: 0.6245876777529482
    high: 1.3754123222470518
    mean: 1.0
    std: 0.0
    values: []
    relative: true
  Tf_theta:
    dist: uniform
    low: 0.7517463146404743
    high: 1.2482536853595259
    mean: 1.0
    std: 0.0
    values: []
    relative: true
  K_theta:
    dist: uniform
    low: 0.05
    high: 3.405154110265984
    mean: 1.0
    std: 0.0
    values: []
    relative: true
  I1zz:
    dist: uniform
    low: 0.8306899729418782
    high: 1.1693100270581218
    mean: 1.0
    std: 0.0
    values: []
    relative: true
  inertia:
    dist: uniform
    low: 0.10381552094065605
    high: 1.896184479059344
    mean: 1.0
    std: 0.0
    values: []
    relative: true
  m2:
    dist: uniform
    low: 0.814219367115672
    high: 1.1857806328843281
    mean: 1.0
    std: 0.0
    values: []
    relative: true
  theta_rest:
    dist: uniform
    low: -1.7193910693364818
    high: 0.12034209773649207
    mean: 1.0
    std: 0.0
    values: []
    relative: false
  deadband:
    dist: uniform
    low: 0.755599639039602
    high: 1.244400360960398
    mean: 1.0
    std: 0.0
    values: []
    relative: true
  delay:
    dist: uniform
    low: 0.642272823848175
    high: 1.357727176151825
    mean: 1.0
    std: 0.0
    values: []
    relative: true
variation: {}
control_jitter: 0.0
push_rate_hz: 0.0
push_std: 0.0
process_noise:
  rms: 0.00014931038985360338
  tau: 0.03485370896008519
