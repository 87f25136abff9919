# The embedded world (selfd/world/presets.py): each dataset is a preset rendered on demand.
# A dataset entry holds selfd.data.prepare options; `camera` is the preset whose camera the
# `cil` baseline assumes. Sizes come from the profile (image_size, scale, samples).
family: synthetic
seed: 0                      # the world's seed: every split is drawn from it
encoding: raw
datasets:
  nuscenes_boston: {source: nuscenes_boston, camera: nuscenes_boston}
  nuscenes_singapore: {source: nuscenes_singapore, camera: nuscenes_singapore}
  argoverse: {source: argoverse, camera: argoverse}
  waymo: {source: waymo, camera: waymo}
  web: {source: web, camera: null, hours: '${profile.web_hours}',
        seconds_per_hour: '${profile.web_seconds_per_hour}'}
