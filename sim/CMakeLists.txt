# ratslam_sim: the simulated world, its routes and the simulation as a dataset; and the
# ratslam-sim command line tool, which renders routes into image folders.
add_library(ratslam_sim
  routes.cc
  sim.cc
)
target_link_libraries(ratslam_sim PUBLIC ratslam_dataset)
ratslam_warnings(ratslam_sim)

add_executable(ratslam-sim ratslam_sim_main.cc)
target_link_libraries(ratslam-sim PRIVATE ratslam_sim CLI11::CLI11 nlohmann_json::nlohmann_json)
ratslam_warnings(ratslam-sim)
