# The installed package: `find_package(nanotune)` gives the namespaced module targets
# (nanotune::nn, nanotune::train, ...), and `cpack -G DEB` a Debian package of the
# executable, its data, the libraries and headers, and the Python LCM bindings.
include(CMakePackageConfigHelpers)
set(NANOTUNE_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/nanotune)
install(EXPORT nanotuneTargets NAMESPACE nanotune:: DESTINATION ${NANOTUNE_CMAKE_DIR} COMPONENT dev)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/nanotuneConfig.cmake.in
  ${PROJECT_BINARY_DIR}/nanotuneConfig.cmake INSTALL_DESTINATION ${NANOTUNE_CMAKE_DIR})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/nanotuneConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/nanotuneConfig.cmake ${PROJECT_BINARY_DIR}/nanotuneConfigVersion.cmake
  DESTINATION ${NANOTUNE_CMAKE_DIR} COMPONENT dev)

# The daemon as a system service (packaging/, docs/daemon.md): the unit, its user
# (sysusers.d, created by the postinst), an example of its settings, its documentation.
install(FILES ${PROJECT_SOURCE_DIR}/packaging/nanotune-daemon.service DESTINATION lib/systemd/system
        COMPONENT runtime)
install(FILES ${PROJECT_SOURCE_DIR}/packaging/nanotune.sysusers DESTINATION lib/sysusers.d RENAME nanotune.conf
        COMPONENT runtime)
install(FILES ${PROJECT_SOURCE_DIR}/packaging/daemon.json ${PROJECT_SOURCE_DIR}/packaging/nanotune-daemon.default
        DESTINATION ${CMAKE_INSTALL_DATADIR}/doc/nanotune/examples COMPONENT runtime)
install(FILES ${PROJECT_SOURCE_DIR}/docs/daemon.md DESTINATION ${CMAKE_INSTALL_DATADIR}/doc/nanotune COMPONENT runtime)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA ${PROJECT_SOURCE_DIR}/packaging/postinst)

set(CPACK_PACKAGE_NAME nanotune)
set(CPACK_PACKAGE_VENDOR "nanotune")
set(CPACK_PACKAGE_CONTACT "nanotune maintainers <nanotune@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "${PROJECT_DESCRIPTION}")
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
# Run-time libraries from Debian, found by dpkg-shlibdeps from what the binary links.
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
# The headers and CMake files need the -dev packages of what the public headers include.
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "libeigen3-dev, libceres-dev, libopencv-dev, liblcm-dev, python3")
# lcm-spy (liblcm-bin) and LCM's Java library decode the channels with nanotune-msgs.jar.
set(CPACK_DEBIAN_PACKAGE_SUGGESTS "liblcm-bin, liblcm-java, default-jre-headless")
set(CPACK_DEB_COMPONENT_INSTALL OFF)
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
include(CPack)
