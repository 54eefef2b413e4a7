# ratslam_dataset_args: the dataset options of the command-line tools. A target above
# ratslam_dataset and ratslam_sim because `--dataset sim` opens the simulator.
add_library(ratslam_dataset_args dataset_args.cc)
target_link_libraries(ratslam_dataset_args PUBLIC ratslam_dataset CLI11::CLI11 PRIVATE ratslam_sim)
ratslam_warnings(ratslam_dataset_args)
