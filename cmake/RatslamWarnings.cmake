# ratslam_warnings(<target>): the warning flags every target of our own code builds with.
# Generated code (protobuf) does not use this; its headers are included as SYSTEM.
function(ratslam_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wshadow -Wnon-virtual-dtor
                                           -Woverloaded-virtual -Wconversion-null)
  # Clang checks the locking that ABSL_GUARDED_BY and friends declare.
  if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    target_compile_options(${target} PRIVATE -Wthread-safety)
  endif()
  if(RATSLAM_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()
