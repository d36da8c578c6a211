# LCM messages of nanotune (package nanotune_msgs). Every message starts with int64_t utime.
file(GLOB NANOTUNE_LCM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.lcm)
if(NANOTUNE_LCM_SOURCES)
  nanotune_lcm_generate(TARGET nanotune_lcm_types PACKAGE nanotune_msgs SOURCES ${NANOTUNE_LCM_SOURCES})
  add_library(nanotune::lcm_types ALIAS nanotune_lcm_types)
  set_target_properties(nanotune_lcm_types PROPERTIES EXPORT_NAME lcm_types)
  install(TARGETS nanotune_lcm_types EXPORT nanotuneTargets)
  # Java classes of the types in one jar, so that LCM's own lcm-spy decodes every
  # nanotune channel: CLASSPATH=/usr/share/java/nanotune-msgs.jar lcm-spy --lcm-url=URL
  # (docs/daemon.md). Built when a JDK and Debian's liblcm-java are there.
  find_program(NANOTUNE_JAVAC javac)
  find_program(NANOTUNE_JAR jar)
  set(NANOTUNE_LCM_JAVA_JAR /usr/share/java/lcm.jar CACHE FILEPATH "LCM's Java library (liblcm-java)")
  if(NANOTUNE_JAVAC AND NANOTUNE_JAR AND EXISTS ${NANOTUNE_LCM_JAVA_JAR})
    set(java_dir ${CMAKE_CURRENT_BINARY_DIR}/lcm_gen/java)
    set(java_jar ${CMAKE_CURRENT_BINARY_DIR}/nanotune-msgs.jar)
    set(java_sources "")
    foreach(src ${NANOTUNE_LCM_SOURCES})
      get_filename_component(type ${src} NAME_WE)
      list(APPEND java_sources ${java_dir}/src/nanotune_msgs/${type}.java)
    endforeach()
    add_custom_command(
      OUTPUT ${java_jar}
      COMMAND ${CMAKE_COMMAND} -E rm -rf ${java_dir}
      COMMAND ${LCM_GEN_EXECUTABLE} --java --jpath ${java_dir}/src ${NANOTUNE_LCM_SOURCES}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${java_dir}/classes
      COMMAND ${NANOTUNE_JAVAC} -nowarn -cp ${NANOTUNE_LCM_JAVA_JAR} -d ${java_dir}/classes
              ${java_sources}
      COMMAND ${NANOTUNE_JAR} cf ${java_jar} -C ${java_dir}/classes .
      DEPENDS ${NANOTUNE_LCM_SOURCES}
      COMMENT "lcm-gen --java + javac: nanotune-msgs.jar for lcm-spy"
      VERBATIM)
    add_custom_target(nanotune_lcm_java ALL DEPENDS ${java_jar})
    install(FILES ${java_jar} DESTINATION ${CMAKE_INSTALL_DATADIR}/java COMPONENT runtime)
  endif()
else()
  add_library(nanotune_lcm_types INTERFACE)
  target_link_libraries(nanotune_lcm_types INTERFACE PkgConfig::LCM)
endif()
