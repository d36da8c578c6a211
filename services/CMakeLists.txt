# services: the LCM daemon's parts (to come: issue 12). Until it has sources, an
# interface target keeps the dependency graph stable.
add_library(nanotune_services INTERFACE)
add_library(nanotune::services ALIAS nanotune_services)
target_link_libraries(nanotune_services INTERFACE nanotune::gapmodel nanotune::quant)
