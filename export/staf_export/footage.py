"""Which footage and stills train the models and which are held out: (file, scale, first
frame, frames) per clip, (file, scale) per still; the files are looked up in the data folders.
Plain lists without PyTorch, so that the benchmarks read them too."""

# Held out, never trained on: cam02.mp4 and the whole single-person Pose2Sim scene.
TRAINING_VIDEOS = [("vtest.avi", 1.0, 0, 300),
                   ("cam01.mp4", 0.2, 0, 100), ("cam01.mp4", 0.3, 0, 100),
                   ("multiperson_cam03.mp4", 0.2, 0, 100), ("multiperson_cam03.mp4", 0.3, 0, 100),
                   ("multiperson_cam04.mp4", 0.25, 0, 100)]
TRAINING_STILLS = [("basketball1.png", 0.8), ("basketball2.png", 0.8), ("messi5.jpg", 1.0),
                   ("astronaut.png", 0.6), ("grace_hopper.jpg", 0.5), ("person.jpg", 0.8),
                   ("kite.jpg", 0.4)]
HELD_OUT = [("cam02.mp4", 0.2, 0, 100), ("singleperson_cam01.mp4", 0.2, 0, 100)]
# The ten clips of shared/data/footage, ten other scenes, at about 368 rows (--more-scenes).
MORE_SCENES = [("intel__one-by-one-person-detection_indoor.mp4", 0.85, 300, 100),
               ("mmaction2__demo_armwrestling.mp4", 1.0, 0, 100),
               ("mmaction2__demo_skeleton_two_people_indoor.mp4", 0.34, 0, 72),
               ("mmaction2__test_video_structuralize_basketball.mp4", 1.0, 0, 100),
               ("mmhuman3d__single_person_demo_basketball.mp4", 0.2, 0, 40),
               ("mmskeleton__ta_chi_single.mp4", 1.0, 0, 100),
               ("phalp__vid_indoor_track_single.mp4", 0.34, 0, 100),
               ("sam2__juggle_park_single.mp4", 0.5, 0, 100),
               ("sports2d__demo3_runner_single.mp4", 1.0, 0, 47),
               ("sports2d__demo4_indoor_walk.mp4", 0.5, 0, 100)]
