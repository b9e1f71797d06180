# trocar::control: no sources yet (see the open control issue); it already carries its dependency edge.
trocar_add_module(control PUBLIC_DEPS trocar::planning)
