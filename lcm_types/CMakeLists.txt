# LCM messages of nanotune (package nanotune_msgs). Every message starts with int64_t utime.
file(GLOB NANOTUNE_LCM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.lcm)
if(NANOTUNE_LCM_SOURCES)
  nanotune_lcm_generate(TARGET nanotune_lcm_types PACKAGE nanotune_msgs SOURCES ${NANOTUNE_LCM_SOURCES})
else()
  add_library(nanotune_lcm_types INTERFACE)
  target_link_libraries(nanotune_lcm_types INTERFACE PkgConfig::LCM)
endif()
