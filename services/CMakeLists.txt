# services: the LCM daemon's parts (docs/daemon.md). Links to nanotune_core until
# core is split into its module targets.
find_package(OpenSSL REQUIRED)
file(GLOB_RECURSE NANOTUNE_SERVICES_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(nanotune_services ${NANOTUNE_SERVICES_SOURCES})
target_link_libraries(nanotune_services PUBLIC nanotune_gapmodel nanotune_quant nanotune_core
  nanotune_lcm_types nlohmann_json::nlohmann_json OpenSSL::Crypto)
