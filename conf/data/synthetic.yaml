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
  # relit twins of a target's val split (selfd.data.prepare time_of_day): the same scenes, all at
  # day or all at night, so Table 3's "night is harder" gate compares scene by scene (claims.py)
  nuscenes_singapore_day: {source: nuscenes_singapore, camera: nuscenes_singapore, time_of_day: day}
  nuscenes_singapore_night: {source: nuscenes_singapore, camera: nuscenes_singapore, time_of_day: night}
  waymo_day: {source: waymo, camera: waymo, time_of_day: day}
  waymo_night: {source: waymo, camera: waymo, time_of_day: night}
# Table 3's targets: the paper's three and the relit twins (real data has no twins)
harsh_targets: [nuscenes_singapore, argoverse, waymo, nuscenes_singapore_day, nuscenes_singapore_night,
                waymo_day, waymo_night]
