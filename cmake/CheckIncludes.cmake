# The include check (ctest include_boundaries): fails when a file includes across a boundary
# the module table of docs/architecture.md forbids. Run as
#   cmake -DROOT=<source dir> -P cmake/CheckIncludes.cmake
# Rules (folder of the including file -> include prefixes it may not use):
#   server/, storage/, proto/, readers/, training/ -> client/, edge/  (the server never sees the
#                                                    client)
#   client/ -> server/, storage/  (the client knows the wire (proto/) and common/ only)
#   edge/ -> the server beyond server/core/, storage/  (the estimators on the robot's side)
#   common/ -> client/, server/, storage/, proto/, readers/  (common/ is below everything)
if(NOT DEFINED ROOT)
  message(FATAL_ERROR "CheckIncludes.cmake: -DROOT=<source dir> is required")
endif()

set(violations "")
function(check_folder folder forbidden_regex)
  file(GLOB_RECURSE files RELATIVE ${ROOT} ${ROOT}/${folder}/*.h ${ROOT}/${folder}/*.cc)
  foreach(file IN LISTS files)
    file(STRINGS ${ROOT}/${file} lines REGEX "^[ \t]*#[ \t]*include[ \t]*\"")
    set(number 0)
    foreach(line IN LISTS lines)
      string(REGEX REPLACE "^[ \t]*#[ \t]*include[ \t]*\"([^\"]*)\".*" "\\1" included "${line}")
      if(included MATCHES "${forbidden_regex}")
        set(violations "${violations}\n  ${file}: #include \"${included}\"")
      endif()
    endforeach()
  endforeach()
  set(violations "${violations}" PARENT_SCOPE)
endfunction()

foreach(folder server storage proto readers training)
  check_folder(${folder} "^(client|edge)/")
endforeach()
check_folder(client "^(server/|storage/)")
check_folder(edge "^(server/(api|http|pipeline|service)/|server/[^/]+\\.h$|storage/)")
check_folder(common "^(client/|server/|storage/|proto/|readers/)")

if(NOT violations STREQUAL "")
  message(FATAL_ERROR "includes across module boundaries (docs/architecture.md):${violations}")
endif()
message(STATUS "include boundaries hold")
