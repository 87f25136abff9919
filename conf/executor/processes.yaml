# N local worker processes sharing one cache (a file lock per stage key).
name: processes
workers: 2
threads_per_worker: 1        # torch threads in each worker
