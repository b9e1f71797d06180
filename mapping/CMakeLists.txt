# trocar::mapping: RCM spherical depth maps, the Embree scene of the obstacles, the OctoMap tissue
# model. Embree and OctoMap stay behind pimpls (PRIVATE).
trocar_add_module(mapping
  SOURCES src/depth_map.cpp src/swept_cylinder.cpp src/raycast_scene.cpp src/tissue_map.cpp
          src/instrument_tracks.cpp src/synthetic_scenes.cpp
  PUBLIC_DEPS trocar::common
  PRIVATE_DEPS embree octomap)
