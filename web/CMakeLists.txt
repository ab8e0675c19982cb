# The browser viewer: vite turns index.html + src/ into web/dist (served by mapserver at /),
# again whenever one of these files changes. Part of ALL. Needs the npm packages of
# package-lock.json in web/node_modules (deploy/install-web-deps.sh); nothing is downloaded here.
find_program(MAPSERVER_NPM npm)
if(NOT MAPSERVER_NPM)
  message(WARNING "npm not found: the web viewer (web/dist) will not be built")
  return()
endif()

set(web_sources
  index.html
  vite.config.js
  package.json
  package-lock.json
  src/api.js
  src/cells.js
  src/costmap.js
  src/main.js
  src/overlays.js
  src/style.css
  src/urlstate.js)
list(TRANSFORM web_sources PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)

set(web_stamp ${CMAKE_CURRENT_BINARY_DIR}/web_dist.stamp)
add_custom_command(
  OUTPUT ${web_stamp}
  COMMAND bash -c "test -x node_modules/.bin/vite || { echo 'web: web/node_modules is missing or stale: run deploy/install-web-deps.sh' >&2; exit 1; }"
  COMMAND ${MAPSERVER_NPM} run build --silent -- --logLevel warn
  COMMAND ${CMAKE_COMMAND} -E touch ${web_stamp}
  WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
  DEPENDS ${web_sources}
  BYPRODUCTS ${CMAKE_CURRENT_SOURCE_DIR}/dist/index.html
  COMMENT "Building the web viewer into web/dist (vite)"
  VERBATIM)
add_custom_target(web_viewer ALL DEPENDS ${web_stamp})
