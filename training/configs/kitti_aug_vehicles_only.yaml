# Table 4 "vehicles only": no pole cutouts (sky halving kept).
base: kitti_final.yaml
name: kitti_aug_vehicles_only
sem_aug: {poles: false}
