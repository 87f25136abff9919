# Real datasets read by the adapters (selfd/data/adapters): point the roots at your copies, e.g.
#   python -m selfd.sweep +table=architecture data=real data.roots.nuscenes=/data/nuscenes
# A dataset entry holds selfd.data.prepare options; a `val:` entry overrides them for the
# validation split (by default the same root: give data.val_roots.<name> a held-out copy).
# Every entry is prepared with kind=adapter (selfd/sweep/build.py): prepare refuses anything but
# the real dataset, never a world preset of the same name; a root left null stops the sweep
# before it runs. `camera` is the world preset whose camera the `cil` baseline assumes.
family: real
seed: 0
encoding: jpeg
roots: {nuscenes: null, argoverse: null, waymo: null, web: null}
val_roots:
  nuscenes: ${data.roots.nuscenes}
  argoverse: ${data.roots.argoverse}
  waymo: ${data.roots.waymo}
datasets:
  nuscenes_boston: {source: nuscenes, root: '${data.roots.nuscenes}', split: nuscenes_boston,
                    camera: nuscenes_boston, val: {root: '${data.val_roots.nuscenes}'}}
  nuscenes_singapore: {source: nuscenes, root: '${data.roots.nuscenes}',
                       split: nuscenes_singapore, camera: nuscenes_singapore,
                       val: {root: '${data.val_roots.nuscenes}'}}
  argoverse: {source: argoverse, root: '${data.roots.argoverse}', split: argoverse,
              camera: argoverse, val: {root: '${data.val_roots.argoverse}'}}
  waymo: {source: waymo, root: '${data.roots.waymo}', split: waymo, camera: waymo,
          val: {root: '${data.val_roots.waymo}'}}
  web: {source: video, root: '${data.roots.web}', split: web, camera: null, fps: 2.0}
harsh_targets: [nuscenes_singapore, argoverse, waymo]   # Table 3's (real video has no relit twins)
