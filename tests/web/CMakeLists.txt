# The web viewer in real headless Chromium (Debian's /usr/bin/chromium, playwright-core from
# web/node_modules) against the real mapserver with the real kitti00-semantic-mini scans.
# Screenshots: build/test-artifacts/web/.
if(NOT MAPSERVER_BUILD_SERVER)
  return()
endif()
find_program(MAPSERVER_NODE node)
if(NOT MAPSERVER_NODE)
  message(WARNING "node not found: web_viewer_browser_test is not registered")
  return()
endif()

add_test(NAME web_viewer_browser_test
  COMMAND ${MAPSERVER_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/viewer_test.mjs)
set_tests_properties(web_viewer_browser_test PROPERTIES
  ENVIRONMENT "MAPSERVER_BIN_DIR=${CMAKE_BINARY_DIR}/bin;MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR};MAPSERVER_ARTIFACT_DIR=${CMAKE_BINARY_DIR}/test-artifacts/web"
  TIMEOUT 480
  # A browser with software WebGL plus the server: keep it from competing with other tests.
  RUN_SERIAL TRUE
  LABELS "web")
