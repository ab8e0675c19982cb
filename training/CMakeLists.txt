# Training tools for the dynamics estimators; models/ holds the trained defaults.
add_subdirectory(forest)
add_subdirectory(cnn)
add_subdirectory(road)
add_subdirectory(map_evidence)
add_subdirectory(map_labels)
