# Pseudo-labelers (selfd/labelers/label.py LabelerConfig; docs/ARCHITECTURE.md, Pseudo-labelers). SelfD's default:
# S what-if queries per frame, speed ~ U[0, v_max], command ~ U{left, forward, right}.
name: whatif_uniform
queries: 10                  # S (the paper does not give it)
v_max: 12.0                  # m/s: the sources drive at up to ~12 m/s
quality_threshold: null      # drop labels whose teacher sigma is below this; null: keep all
