# The training side (training/): the CNN's dataset export and its parity with PyTorch, and the
# forest's training tool, each on real scans.
set(_cnn_test_defs
  MAPSERVER_DEFAULT_MODEL_DIR="${MAPSERVER_MODEL_DIR}"
  MAPSERVER_DEFAULT_BIN_DIR="${CMAKE_BINARY_DIR}/bin")

mapserver_test(cnn_dataset_test SOURCES cnn_dataset_test.cc LIBS mapserver_cnn_dataset mapserver_cnn_npy)

if(MAPSERVER_TORCH_PYTHON)
  mapserver_test(cnn_python_test SOURCES cnn_python_test.cc
    LIBS mapserver_dynamics_cnn mapserver_cnn_dataset mapserver_cnn_npy mapserver_readers nlohmann_json::nlohmann_json)
  target_compile_definitions(cnn_python_test PRIVATE ${_cnn_test_defs}
    MAPSERVER_TORCH_PYTHON="${MAPSERVER_TORCH_PYTHON}"
    MAPSERVER_CNN_TRAINING_DIR="${MAPSERVER_CNN_TRAINING_DIR}")
  add_dependencies(cnn_python_test export_cnn_dataset)
endif()

# Runs build/bin/train_dynamics_forest on 2 real scans into a temp dir and loads its output.
mapserver_test(train_dynamics_forest_smoke_test SOURCES train_dynamics_forest_smoke_test.cc
  LIBS mapserver_dynamics_forest)
target_compile_definitions(train_dynamics_forest_smoke_test PRIVATE
  MAPSERVER_DEFAULT_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
add_dependencies(train_dynamics_forest_smoke_test train_dynamics_forest train_road_classifier train_map_evidence
  derive_map_labels export_cnn_dataset)

# The map-evidence fit on synthetic samples drawn from a known fusion.
mapserver_test(map_evidence_fit_test SOURCES map_evidence_fit_test.cc LIBS mapserver_map_evidence_fit)

# Labels derived from the map of a synthetic drive (self-supervision, issue 19).
mapserver_test(map_labels_test SOURCES map_labels_test.cc LIBS mapserver_map_labels)
