# quant: the integer-only GAP8 path (to come: issue 11). Until it has sources, an
# interface target keeps the dependency graph stable.
add_library(nanotune_quant INTERFACE)
add_library(nanotune::quant ALIAS nanotune_quant)
target_link_libraries(nanotune_quant INTERFACE nanotune::train)
