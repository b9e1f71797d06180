# trocar::perception: no sources yet (see the open perception issue); it already carries its dependency edge.
trocar_add_module(perception PUBLIC_DEPS trocar::common)
