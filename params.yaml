# Every tunable number of the pipeline, at the default (laptop) scale: `make run` finishes on a
# 2-core machine. params/smoke.yaml and params/paper.yaml are overlays over this file; `scale`
# picks one (`make run SCALE=smoke` sets it). Validated by pipeline/config.py: an unknown key or
# an out-of-range value stops the stage before any work starts.
scale: default

run:
  seed: 0
  num_cpus: null        # embedded Ray cluster size; null = every CPU of this machine

noise:                  # Perlin noise on the controllers' actions (pipeline/noise.py)
  octaves: 2
  period: 20.0          # env steps per period of the slowest octave
  amplitude: 0.3        # peak |noise| in action units
  persistence: 0.5
  random_phase: true
  channels: [true, true, true, false]   # x, y, z noisy; gripper not
  # reference code: octaves 3, period 1000, amplitude 0.5, random_phase false (a tiny drift)

collect:                # collection stage (pipeline/collect.py, dvc stage collect@<dataset>)
  datasets:
    block:
      env: ReSkill/BlockCollect-v0
      controllers: {push: 1.0, pick_and_place: 1.0}   # relative weights per episode
      episodes: 4000
    hook:
      env: ReSkill/HookCollect-v0
      controllers: {hook: 1.0}
      episodes: 2000
  horizon: 10           # keep a trajectory only if it is longer than this (skill horizon H)
  keep_failed: true     # keep unsuccessful trajectories (flagged success = false)
  stop_on_success: true # end a trajectory at the first successful step
  episodes_per_shard: 1000
  episodes_per_task: 10 # scheduling granularity; does not change the data
  num_actors: null      # null = one actor per CPU of the Ray cluster
