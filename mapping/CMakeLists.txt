# trocar::mapping: no sources yet (see the open mapping issue); it already carries its dependency edge.
trocar_add_module(mapping PUBLIC_DEPS trocar::common)
