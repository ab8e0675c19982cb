# forest training tool (train_dynamics_forest): trains models/dynamics/forest_{2,3}class.yml.gz.
mapserver_executable(train_dynamics_forest SOURCES train_dynamics_forest.cc)
target_link_libraries(train_dynamics_forest PRIVATE mapserver_dynamics_forest mapserver_readers mapserver_map_labels mapserver_cnn_dataset CLI11::CLI11)
target_compile_definitions(train_dynamics_forest PRIVATE
  MAPSERVER_DEFAULT_DATA_DIR="${MAPSERVER_DATA_DIR}"
  MAPSERVER_MODEL_DIR="${MAPSERVER_MODEL_DIR}")
# GCC 12 at -O2 -g reports a false "potential null pointer dereference" inside CLI11's
# detail::split (std::string relocation) when inlined here; our code is not involved.
target_compile_options(train_dynamics_forest PRIVATE -Wno-null-dereference)
