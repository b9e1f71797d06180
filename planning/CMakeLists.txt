# trocar::planning: no sources yet (see the open planner issues); it already carries its dependency edges.
trocar_add_module(planning PUBLIC_DEPS trocar::mapping trocar::perception)
