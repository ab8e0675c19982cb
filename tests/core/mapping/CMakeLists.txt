mapserver_test(break_points_test SOURCES break_points_test.cc LIBS mapserver_mapping)
mapserver_test(multi_class_map_test SOURCES multi_class_map_test.cc LIBS mapserver_mapping)
mapserver_test(block_cache_test SOURCES block_cache_test.cc LIBS mapserver_mapping)
mapserver_test(scan_scratch_test SOURCES scan_scratch_test.cc LIBS mapserver_mapping)
mapserver_test(export_test SOURCES export_test.cc LIBS mapserver_map_export octomap octomath)
mapserver_test(baselines_test SOURCES baselines_test.cc LIBS mapserver_mapping)
# The block codec on real scans (helpers shared with the storage tests).
mapserver_test(block_codec_test SOURCES block_codec_test.cc LIBS mapserver_mapping mapserver_readers)
mapserver_test(map_evidence_test SOURCES map_evidence_test.cc LIBS mapserver_mapping)
