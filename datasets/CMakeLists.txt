# trocar::datasets: no sources yet (see the open datasets issue); depends on common only.
trocar_add_module(datasets PUBLIC_DEPS trocar::common)
