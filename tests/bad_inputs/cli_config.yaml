# Config, preset, override and run-directory errors of `fuzzyrl train / eval / export / sweep` (H1).
# Every case must be refused before any work starts: exit 2, one line on stderr naming the key,
# the value and what is allowed, no traceback, and no run directory (the runner's cwd is a temp dir).
cases:
  # --- values: ranges, finiteness, lengths (P1)
  - {id: p1-start-jitter-nan, kind: cli, args: [train, p1_smoke, "start_jitter=[nan,0.05]"], match: "start_jitter\\[0\\]: nan is not in \\[0, 10\\]"}
  - {id: p1-start-jitter-inf, kind: cli, args: [train, p1_smoke, "start_jitter=[0.03,inf]"], match: "start_jitter\\[1\\]: inf is not in"}
  - {id: p1-start-jitter-short, kind: cli, args: [train, p1_smoke, "start_jitter=[0.1]"], match: "start_jitter: \\[0\\.1\\] has 1 values, expected 2"}
  - {id: p1-seeds-huge, kind: cli, args: [train, p1_smoke, "seeds=1000000000"], match: "seeds: 1000000000 learners need about [0-9.]+ [TP]iB \\(estimate\\), more than the memory budget of 16 GiB; at most \\d+"}
  - {id: p1-seeds-zero, kind: cli, args: [train, p1_smoke, "seeds=0"], match: "seeds: 0 is not in \\[1, inf\\)"}
  - {id: p1-maps-empty, kind: cli, args: [train, p1_smoke, "maps=[]"], match: "maps: \\[\\] is empty"}
  - {id: p1-log-every-zero, kind: cli, args: [train, p1_smoke, "log_every=0"], match: "log_every: 0 is not in \\[1, inf\\)"}
  - {id: p1-log-every-negative, kind: cli, args: [train, p1_smoke, "log_every=-5"], match: "log_every: -5 is not in \\[1, inf\\)"}
  - {id: p1-checkpoint-every-zero, kind: cli, args: [train, p1_smoke, "checkpoint_every=0"], match: "checkpoint_every: 0 is not in \\[1, inf\\)"}
  - {id: p1-steps-zero, kind: cli, args: [train, p1_smoke, "steps=0"], match: "steps: 0 is not in \\[1, inf\\)"}
  - {id: p1-steps-huge, kind: cli, args: [train, p1_smoke, "steps=100000000000000"], match: "steps: 100000000000000 steps need about .* at most \\d+"}
  - {id: p1-fr-iterations-negative, kind: cli, args: [train, p1_smoke, "fcs.fr_iterations=-1"], match: "fcs\\.fr_iterations: -1 is not in \\[0, inf\\)"}
  - {id: p1-halve-after-negative, kind: cli, args: [train, p1_smoke, "fcs.halve_after=-1"], match: "fcs\\.halve_after: -1 is not in \\[1, inf\\)"}
  - {id: p1-ltm-relapse-tabu-negative, kind: cli, args: [train, p1_smoke, "fcs.ltm_relapse_tabu=-2"], match: "fcs\\.ltm_relapse_tabu: -2 is not in \\[0, inf\\)"}
  - {id: p1-length-factor-zero, kind: cli, args: [train, p1_smoke, "sweep.length_factor=[0.0]"], match: "sweep\\.length_factor: 0\\.0 is not in \\(0, 100\\]"}
  - {id: p1-pm-nan, kind: cli, args: [train, p1_smoke, "fcs.pm=nan"], match: "fcs\\.pm: nan is not in \\[0, 1\\]"}
  - {id: p1-stop-choice, kind: cli, args: [train, p1_smoke, "stop=forever"], match: "stop: 'forever' is not one of 'escape', 'first_solve'"}
  - {id: p1-threads-zero, kind: cli, args: [train, p1_smoke, "threads=0"], match: "threads: 0 is not in \\[1, 1024\\]"}
  - {id: p1-seed-negative, kind: cli, args: [train, p1_smoke, "seed=-1"], match: "seed: -1 is not in \\[0, 2\\.14748e\\+09\\]"}
  # --- maps and evaluation settings, checked before training
  - {id: p1-eval-maps-unknown, kind: cli, args: [train, p1_smoke, "eval_maps=[nope]"], match: "eval_maps\\[0\\]: map 'nope': not a built-in map \\(corridor_083"}
  - {id: p1-eval-steps-zero, kind: cli, args: [train, p1_smoke, "eval_steps=0"], match: "eval_steps: 0 is not in \\[1, inf\\)"}
  - {id: p1-eval-starts-zero, kind: cli, args: [train, p1_smoke, "eval_starts=0"], match: "eval_starts: 0 is not in \\[1, inf\\)"}
  - {id: p1-trajectory-learners-negative, kind: cli, args: [train, p1_smoke, "trajectory_learners=-1"], match: "trajectory_learners: -1 is not in \\[0, inf\\)"}
  - {id: p1-map-file-missing, kind: cli, args: [train, p1_smoke, "maps=[missing.json]"], match: "maps\\[0\\]: missing\\.json: map file not found"}
  - {id: p1-random-maze-huge, kind: cli, args: [train, p1_smoke, "maps=[random_maze:3000x3000]"], match: "maps\\[0\\]: 'random_maze:3000x3000' has 9000000 cells, more than the 10000 allowed"}
  - {id: p1-map-file-not-json, kind: cli, args: [train, p1_smoke, "maps=[m.json]"], files: {m.json: "{not json"}, match: "maps\\[0\\]: m\\.json: not valid JSON"}
  # --- overrides: form, YAML, types, unknown keys, interpolation
  - {id: override-no-equals, kind: cli, args: [train, p1_smoke, "seeds"], match: "override 'seeds' is not of the form key=value"}
  - {id: override-yaml-error, kind: cli, args: [train, p1_smoke, "seeds=[1,"], match: "override 'seeds=\\[1,': not a valid value"}
  - {id: override-wrong-type, kind: cli, args: [train, p1_smoke, "seeds=abc"], match: "seeds: Value 'abc' of type 'str' could not be converted to Integer"}
  - {id: override-unknown-key, kind: cli, args: [train, p1_smoke, "nosuchkey=1"], match: "nosuchkey: Key 'nosuchkey' not in 'Config'"}
  - {id: override-env-resolver, kind: cli, args: [train, p1_smoke, "device=${oc.env:HOME}"], match: "device: '\\$\\{oc\\.env:HOME\\}': interpolation not allowed"}
  - {id: override-missing-reference, kind: cli, args: [train, p1_smoke, "seeds=${nope}"], match: "seeds: Interpolation key 'nope' not found"}
  # --- presets: YAML errors, trainer names, interpolation
  - {id: preset-yaml-error, kind: cli, args: [train, bad.yaml], files: {bad.yaml: "trainer: online_fcs\nseeds: [1,\n"}, match: "bad\\.yaml: not valid YAML: while parsing"}
  - {id: preset-not-a-mapping, kind: cli, args: [train, list.yaml], files: {list.yaml: "- 1\n- 2\n"}, match: "list\\.yaml: a config file must hold a mapping of keys"}
  - {id: preset-no-trainer, kind: cli, args: [train, none.yaml], files: {none.yaml: "seeds: 2\n"}, match: "none\\.yaml: no 'trainer:' key \\(one of approach_ball, online_fcs"}
  - {id: preset-trainer-path, kind: cli, args: [train, os.yaml], files: {os.yaml: "trainer: ../../os\n"}, match: "trainer: '\\.\\./\\.\\./os' is not one of approach_ball, online_fcs, q_teaching, dogged, ensemble_tbf, ppo"}
  - {id: preset-trainer-module, kind: cli, args: [train, os.yaml], files: {os.yaml: "trainer: os\n"}, match: "trainer: 'os' is not one of approach_ball"}
  - {id: preset-trainer-not-a-string, kind: cli, args: [train, t.yaml], files: {t.yaml: "trainer: [online_fcs]\n"}, match: "trainer: \\['online_fcs'\\] is not one of"}
  - {id: preset-env-resolver, kind: cli, args: [train, env.yaml], files: {env.yaml: "trainer: online_fcs\ndevice: ${oc.env:HOME}\n"}, match: "device: '\\$\\{oc\\.env:HOME\\}': interpolation not allowed"}
  - {id: preset-escaped-resolver, kind: cli, args: [train, esc.yaml], files: {esc.yaml: "trainer: online_fcs\ndevice: \\${oc.env:HOME}\n"}, match: "interpolation not allowed"}
  - {id: preset-missing-reference, kind: cli, args: [train, ref.yaml], files: {ref.yaml: "trainer: online_fcs\nseeds: ${nope}\n"}, match: "ref\\.yaml: seeds: Interpolation key 'nope' not found"}
  - {id: preset-unknown-key, kind: cli, args: [train, u.yaml], files: {u.yaml: "trainer: online_fcs\nseedz: 3\n"}, match: "u\\.yaml: seedz: Key 'seedz' not in 'Config'"}
  - {id: preset-nan, kind: cli, args: [train, n.yaml], files: {n.yaml: "trainer: online_fcs\nmaps: [p1_complex]\nstart_jitter: [.nan, 0.05]\n"}, match: "start_jitter\\[0\\]: nan is not in"}
  - {id: preset-map-beside-missing, kind: cli, args: [train, m.yaml], files: {m.yaml: "trainer: online_fcs\nmaps: [maps/absent.json]\n"}, match: "maps\\[0\\]: maps/absent\\.json: map file not found"}
  - {id: preset-python-tag, kind: cli, args: [train, evil.yaml], files: {evil.yaml: "trainer: online_fcs\ndevice: !!python/object/apply:os.system ['touch @MARKER@']\n"}, match: "evil\\.yaml: not valid YAML: could not determine a constructor for the tag"}
  - {id: preset-inf-literal, kind: cli, args: [train, inf.yaml], files: {inf.yaml: "trainer: online_fcs\nmaps: [p1_complex]\nfcs: {pm: 1e999}\n"}, match: "fcs\\.pm: inf is not in \\[0, 1\\]"}
  - {id: preset-nested-not-a-mapping, kind: cli, args: [train, nest.yaml], files: {nest.yaml: "trainer: online_fcs\nfcs: 3\n"}, match: "nest\\.yaml: fcs: Merge error: int is not a subclass of FCSParams"}
  - {id: override-huge-integer, kind: cli, args: [train, p1_smoke, "log_every=10000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000"], match: "log_every: 100000000000\\.\\.\\. \\(401 digits\\) is too large; allowed \\[1, inf\\)"}
  - {id: override-bool-for-int, kind: cli, args: [train, p1_smoke, "seeds=true"], match: "seeds: Value 'True' of type 'bool' could not be converted to Integer|seeds: .*bool"}
  - {id: preset-duplicate-key, kind: cli, args: [train, dup.yaml], files: {dup.yaml: "trainer: online_fcs\nseeds: 2\nseeds: 3\n"}, match: "dup\\.yaml: not valid YAML: .*found duplicate key seeds"}
  - {id: override-given-twice, kind: cli, args: [train, p1_smoke, "seeds=2", "seeds=3"], match: "seeds: given twice on the command line \\(seeds=2, seeds=3\\)"}
  # --- P4, PPO, P2, P3, P0
  - {id: p4-runs-huge, kind: cli, args: [train, p4_eq18, "runs=1000"], match: "runs: 1000 runs need about [0-9.]+ GiB \\(estimate\\), more than the memory budget of 16 GiB; at most \\d+"}
  - {id: p4-eval-maps-unknown, kind: cli, args: [train, p4_eq18, "eval_maps=[p4_room, nope]"], match: "eval_maps\\[1\\]: map 'nope'"}
  - {id: p4-map-unknown, kind: cli, args: [train, p4_eq18, "map=nope"], match: "map: map 'nope': not a built-in map"}
  - {id: p4-eval-minutes-zero, kind: cli, args: [train, p4_eq18, "eval_minutes=0"], match: "eval_minutes: 0\\.0 is not in \\(0, inf\\)"}
  - {id: p4-trajectory-runs-negative, kind: cli, args: [train, p4_eq18, "trajectory_runs=-1"], match: "trajectory_runs: -1 is not in \\[0, inf\\)"}
  - {id: p4-band-reversed, kind: cli, args: [train, p4_eq18, "band=[1.0,0.3]"], match: "band: \\[1\\.0, 0\\.3\\] needs near < far"}
  - {id: p4-start-jitter-nan, kind: cli, args: [train, p4_eq18, "start_jitter=[nan,0.05]"], match: "start_jitter\\[0\\]: nan is not in"}
  - {id: p4-max-minutes-huge, kind: cli, args: [train, p4_eq18, "max_minutes=1e12"], match: "max_minutes: 1000000000000\\.0 minutes need about .* at most \\d+"}
  - {id: ppo-lr-zero, kind: cli, args: [train, ppo_wheeled_fuzzy, "lr=0"], match: "lr: 0\\.0 is not in \\(0, 1\\]"}
  - {id: ppo-map-unknown, kind: cli, args: [train, ppo_wheeled_fuzzy, "map=nope"], match: "map: map 'nope': not a built-in map"}
  - {id: ppo-num-envs-huge, kind: cli, args: [train, ppo_wheeled_fuzzy, "num_envs=1000000000"], match: "num_envs: 1000000000 envs need about .* at most \\d+"}
  - {id: ppo-start-jitter-negative, kind: cli, args: [train, ppo_wheeled_fuzzy, "start_jitter=[-0.1,0.5]"], match: "start_jitter\\[0\\]: -0\\.1 is not in \\[0, 10\\]"}
  - {id: p2-learners-zero, kind: cli, args: [train, p2_teaching, "learners=0"], match: "learners: 0 is not in \\[1, inf\\)"}
  - {id: p2-lessons-missing, kind: cli, args: [train, p2_teaching, "lessons=absent.json"], match: "lessons: lesson file not found: absent\\.json"}
  - {id: p2-lessons-not-json, kind: cli, args: [train, p2_teaching, "lessons=l.json"], files: {l.json: "[1, 2"}, match: "lessons: l\\.json: not a lesson file \\(invalid JSON"}
  - {id: p2-learners-huge, kind: cli, args: [train, p2_teaching, "learners=1000000000"], match: "learners: 1000000000 learners need about .* at most \\d+"}
  - {id: p3-runs-huge, kind: cli, args: [train, p3_approach, "runs=90000"], match: "runs: 90000 runs need about .* at most \\d+"}
  - {id: p3-session-steps-zero, kind: cli, args: [train, p3_approach, "session_steps=0"], match: "session_steps: 0 is not in \\[1, 1e\\+08\\]"}
  - {id: p3-log-every-zero, kind: cli, args: [train, p3_approach, "log_every=0"], match: "log_every: 0 is not in \\[1, inf\\)"}
  - {id: p0-ball-nan, kind: cli, args: [train, p0_smoke, "ball=[nan,0]"], match: "ball\\[0\\]: nan is not in \\[-100, 100\\]"}
  - {id: p0-rings-decreasing, kind: cli, args: [train, p0_smoke, "rings=[0.5,0.3,0.9]"], match: "rings: needs increasing distances > 0"}
  - {id: p0-population-range, kind: cli, args: [train, p0_smoke, "ga.population=1000000000"], match: "ga\\.population: 1000000000 is not in \\[2, 100000\\]"}
  - {id: p0-population-memory, kind: cli, args: [train, p0_smoke, "ga.population=100000", "ga.trials=1000"], match: "ga\\.population: 100000 individuals need about .* at most \\d+"}
  - {id: p0-checkpoint-every-zero, kind: cli, args: [train, p0_smoke, "checkpoint_every=0"], match: "checkpoint_every: 0 is not in \\[1, inf\\)"}
  - {id: p1-logger-choice, kind: cli, args: [train, p1_smoke, "logger=tensorbord"], match: "logger: 'tensorbord' is not one of 'none', 'csv', 'tensorboard', 'wandb', 'mlflow'"}
  - {id: p2-logger-number, kind: cli, args: [train, p2_teaching, "logger=1"], match: "logger: '1' is not one of 'none', 'csv'"}
  # --- run directories: resume, eval, export
  - {id: resume-not-a-run, kind: cli, args: [train, --resume, nowhere], match: "nowhere is not a run directory \\(no config\\.yaml\\)"}
  - {id: extend-without-resume, kind: cli, args: [train, p1_smoke, --extend], match: "--extend: only with --resume RUN"}
  - id: resume-changes-a-key
    kind: cli
    args: [train, --resume, run, "seeds=3"]
    files: {run/config.yaml: "maps: [p1_complex]\nseeds: 2\nsteps: 100\n", run/trainer.txt: "online_fcs\n"}
    match: "seeds: 3 differs from the run's 2 \\(--resume run keeps the run's config\\.yaml; only threads, device, logger may change; --extend allows raising steps\\)"
  - id: resume-other-map
    kind: cli
    args: [train, --resume, run, "maps=[p1_tight]"]
    files: {run/config.yaml: "maps: [p1_complex]\nseeds: 2\nsteps: 100\n", run/trainer.txt: "online_fcs\n"}
    match: "maps: \\['p1_tight'\\] differs from the run's \\['p1_complex'\\]"
  - id: resume-finished
    kind: cli
    args: [train, --resume, run]
    files: {run/config.yaml: "maps: [p1_complex]\nseeds: 2\nsteps: 100\n", run/trainer.txt: "online_fcs\n", run/results.json: "{}"}
    match: "--resume run: the run has finished \\(results\\.json is there\\); give --extend to continue it with a larger steps"
  - id: extend-lowers-budget
    kind: cli
    args: [train, --resume, run, --extend, "steps=50"]
    files: {run/config.yaml: "maps: [p1_complex]\nseeds: 2\nsteps: 100\n", run/trainer.txt: "online_fcs\n", run/results.json: "{}"}
    match: "steps: 50 is below the run's 100 \\(--extend only raises it\\)"
  - id: resume-trainer-path
    kind: cli
    args: [train, --resume, run]
    files: {run/config.yaml: "seeds: 2\n", run/trainer.txt: "../../os\n"}
    match: "trainer: '\\.\\./\\.\\./os' is not one of approach_ball"
  - id: resume-other-trainer
    kind: cli
    args: [train, p4_eq18, --resume, run]
    files: {run/config.yaml: "maps: [p1_complex]\nseeds: 2\n", run/trainer.txt: "online_fcs\n"}
    match: "the run is trainer 'online_fcs', .*p4_eq18\\.yaml is 'ensemble_tbf'"
  - id: resume-config-yaml-broken
    kind: cli
    args: [train, --resume, run]
    files: {run/config.yaml: "seeds: [2\n", run/trainer.txt: "online_fcs\n"}
    match: "run/config\\.yaml: not valid YAML"
  - id: eval-without-checkpoint
    kind: cli
    args: [eval, run]
    files: {run/config.yaml: "maps: [p1_complex]\nseeds: 2\n", run/trainer.txt: "online_fcs\n"}
    match: "run: no checkpoint yet"
  - {id: eval-not-a-run, kind: cli, args: [eval, nowhere], match: "nowhere is not a run directory"}
  - {id: export-not-a-run, kind: cli, args: [export, nowhere], match: "nowhere is not a run directory"}
  - {id: sweep-trainer-path, kind: cli, args: [sweep, os.yaml, "seeds=[1,2]"], files: {os.yaml: "trainer: ../../os\n"}, match: "fuzzyrl sweep: trainer: '\\.\\./\\.\\./os' is not one of approach_ball"}
  - {id: sweep-maps-missing, kind: cli, args: [sweep, p1_smoke, "fcs.pm=[0.1,0.5]", "eval_maps=[nope]"], match: "fuzzyrl sweep: p1_smoke\\.yaml: eval_maps\\[0\\]: map 'nope'"}
