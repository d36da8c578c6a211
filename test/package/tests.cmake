# Package tests: install into a temporary prefix, build a consumer project against it
# with find_package(nanotune), run the installed executable and the Python bindings, and
# build, install (apt) and run the Debian package. They run the real tools; nothing is
# mocked.
set(NANOTUNE_PACKAGE_TEST_DIR ${CMAKE_BINARY_DIR}/package_test)
find_program(NANOTUNE_PYTHON3 python3 REQUIRED)

add_test(NAME package.install
  COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${CMAKE_BINARY_DIR} -DPREFIX=${NANOTUNE_PACKAGE_TEST_DIR}/prefix
          -P ${CMAKE_CURRENT_SOURCE_DIR}/package/install.cmake)
set_tests_properties(package.install PROPERTIES FIXTURES_SETUP nanotune_installed TIMEOUT 300)

add_test(NAME package.consumer
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/package/consumer_test.sh ${NANOTUNE_PACKAGE_TEST_DIR}/prefix
          ${CMAKE_CURRENT_SOURCE_DIR}/package/consumer ${NANOTUNE_PACKAGE_TEST_DIR}/consumer
          $<TARGET_FILE:nanotune>)
set_tests_properties(package.consumer PROPERTIES FIXTURES_REQUIRED nanotune_installed TIMEOUT 600)

add_test(NAME package.python_bindings
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/package/python_test.sh ${NANOTUNE_PACKAGE_TEST_DIR}/prefix
          ${NANOTUNE_PYTHON3} ${NANOTUNE_PACKAGE_TEST_DIR}/python)
set_tests_properties(package.python_bindings PROPERTIES FIXTURES_REQUIRED nanotune_installed TIMEOUT 300)

add_test(NAME package.layering
  COMMAND ${NANOTUNE_PYTHON3} ${PROJECT_SOURCE_DIR}/scripts/check_layering.py ${PROJECT_SOURCE_DIR})

# The .deb is installed into this machine with apt (CI runs as root): opt-in, since it
# changes the machine; scripts/test.sh turns it on.
option(NANOTUNE_TEST_DEB "Test the Debian package by installing it with apt (needs root)" OFF)
if(NANOTUNE_TEST_DEB)
  add_test(NAME package.deb
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/package/deb_test.sh ${CMAKE_BINARY_DIR} ${NANOTUNE_PACKAGE_TEST_DIR}/deb)
  set_tests_properties(package.deb PROPERTIES TIMEOUT 900 RUN_SERIAL TRUE)
endif()
