# trocar::planning: the DS local planner (and, with the DTR issue, the global planner).
trocar_add_module(planning
  SOURCES src/hermite.cpp src/ds_modulation.cpp src/local_planner.cpp src/dtr.cpp
          src/jerk_limited_filter.cpp
  PUBLIC_DEPS trocar::common trocar::mapping)
