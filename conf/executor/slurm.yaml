# One SLURM job per stage through submitit (`pip install submitit`).
# cluster: null picks SLURM when sbatch is found; "local" runs jobs as local subprocesses
# (submitit's LocalExecutor, used by the tests); "debug" runs them in this process.
name: slurm
cluster: null
folder: ${cache_dir}/submitit  # job scripts and logs
max_parallel: 64              # jobs in flight at once
poll_s: 5.0
timeout_min: 240
partition: null
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
additional: {}                # extra slurm_* parameters, e.g. {account: myproj}
